/* The replay's page controls over viser's client: the heads-up line, camera presets and switches.
   Reads window.__SWARM_VIEW__ = {name, hud, views: {name: [eye, target]}, chase: offset} (world m)
   and the client's window.__viserMutable (three.js camera controls, scene nodes by name) and
   window.__viserSceneTree (the scene nodes' props). */
(() => {
  const D = window.__SWARM_VIEW__;
  const css = "position:fixed;z-index:20;font:13px monospace;background:rgba(255,255,255,.85);" +
    "padding:3px 8px;border-radius:4px;";
  const hud = document.createElement("div");
  hud.id = "swarm-hud";
  hud.style.cssText = css + "bottom:80px;left:8px;white-space:pre;pointer-events:none";
  const bar = document.createElement("div");
  bar.id = "swarm-bar";
  bar.style.cssText = css + "bottom:48px;left:8px";
  const hidden = { "/targets": false, "/graph": false, "/trails": false };
  let mode = "swarm";
  const toScene = (p) => {  /* world (viser) to three.js coordinates: the root node's transform */
    const root = window.__viserMutable && window.__viserMutable.nodeRefFromName[""];
    if (!root) return p;
    root.updateMatrixWorld();
    const m = root.matrixWorld.elements;
    return [0, 1, 2].map((i) => m[i] * p[0] + m[4 + i] * p[1] + m[8 + i] * p[2] + m[12 + i]);
  };
  const look = (eye, target, smooth) => {
    const c = window.__viserMutable && window.__viserMutable.cameraControl;
    if (!c) return;
    const e = toScene(eye), t = toScene(target);
    c.setLookAt(e[0], e[1], e[2], t[0], t[1], t[2], smooth);
  };
  const hudNode = () => {
    const tree = window.__viserSceneTree && window.__viserSceneTree.getState();
    return tree ? tree[D.hud] : undefined;
  };
  const add = (label, onClick, title) => {
    const b = document.createElement("button");
    b.textContent = label;
    b.title = title || "";
    b.style.cssText = "margin:1px;font:12px sans-serif";
    b.onclick = onClick;
    bar.appendChild(b);
    return b;
  };
  for (const name of Object.keys(D.views)) {
    add(name, () => { mode = name; look(D.views[name][0], D.views[name][1], true); }, "camera: " + name);
  }
  add("chase", () => { mode = "chase"; }, "camera: follow the swarm");
  for (const node of Object.keys(hidden)) {
    const b = add(node.slice(1) + " on", () => {
      hidden[node] = !hidden[node];
      b.textContent = node.slice(1) + (hidden[node] ? " off" : " on");
    }, "show or hide the " + node.slice(1));
  }
  const tick = () => {
    const node = hudNode();
    const refs = window.__viserMutable ? window.__viserMutable.nodeRefFromName : {};
    if (node) {
      const props = (node.message && node.message.props) || node.props || {};
      if (props.text !== undefined) hud.textContent = D.name + "   " + props.text;
      const p = (refs[D.hud] && refs[D.hud].position) || null;
      const pose = window.__viserMutable && window.__viserMutable.nodePoseData &&
        window.__viserMutable.nodePoseData[D.hud];
      const at = (pose && pose.position) || props.position || (p && [p.x, p.y, p.z]);
      if (mode === "chase" && at) {
        const target = [at[0], at[1], at[2] - 1.0];
        look([target[0] + D.chase[0], target[1] + D.chase[1], target[2] + D.chase[2]], target, false);
      }
    }
    for (const name of Object.keys(hidden)) {
      if (refs[name]) refs[name].visible = !hidden[name];
    }
    requestAnimationFrame(tick);
  };
  const start = () => {
    document.body.appendChild(hud);
    document.body.appendChild(bar);
    requestAnimationFrame(tick);
  };
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
