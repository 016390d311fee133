/* The replay's page controls over viser's client: the heads-up line, camera presets, layer
   switches and a small script API (window.swarmView) that drives the client's playback bar.
   Reads window.__SWARM_VIEW__ = {name, hud, t0, views: {name: [eye, target]}, follow: {name: offset}}
   (world m; t0: the paper time, s, of the recording's start; follow: the eye's offset from the
   swarm's centre in the views that follow it) and the client's
   window.__viserMutable (three.js camera controls, scene nodes by name) and
   window.__viserSceneTree (the scene nodes' props). */
(() => {
  const D = window.__SWARM_VIEW__;
  const css = "position:fixed;z-index:20;font:13px monospace;background:rgba(255,255,255,.85);" +
    "padding:3px 8px;border-radius:4px;";
  const hud = document.createElement("div");
  hud.id = "swarm-hud";
  hud.style.cssText = css + "top:8px;right:8px;white-space:pre;pointer-events:none";
  const bar = document.createElement("div");
  bar.id = "swarm-bar";
  bar.style.cssText = css + "top:34px;right:8px";
  const hidden = { "/targets": false, "/graph": false, "/trails": false };
  const layerButtons = {};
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
  const hudProps = () => {
    const node = hudNode();
    return node ? (node.message && node.message.props) || node.props || {} : {};
  };
  /* viser's playback bar: its play/pause icon and its time field (s from the recording's start) */
  const timeField = () => document.querySelector(".mantine-NumberInput-input");
  const playButton = () => {
    const f = timeField();
    const row = f && f.closest(".mantine-Paper-root");
    return row ? row.querySelector("button") : null;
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
  const api = {
    /** Show the frame at paper time t (s) and pause; returns false before the recording is loaded. */
    seek(t) {
      const f = timeField();
      if (!f) return false;
      const setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
      setter.call(f, String(Math.max(0, t - D.t0 + 1e-4).toFixed(4)));  /* the frame at t, not the one before */
      f.dispatchEvent(new Event("input", { bubbles: true }));
      return true;
    },
    /** Whether the recording is playing. */
    playing() {
      const b = playButton();
      return !!b && !!b.querySelector("[class*=pause]");
    },
    play() { if (!api.playing() && playButton()) playButton().click(); },
    pause() { if (api.playing()) playButton().click(); },
    /** The paper time (s) of the frame shown, from the heads-up line's scene node. */
    time() {
      const m = /t =\s*(-?[\d.]+) s/.exec(hudProps().text || "");
      return m ? parseFloat(m[1]) : NaN;
    },
    /** Show or hide a layer: "targets", "graph" or "trails". */
    layer(name, on) {
      const node = "/" + name;
      if (!(node in hidden)) throw new Error("no layer " + name + "; layers: targets, graph, trails");
      hidden[node] = !on;
      layerButtons[node].textContent = name + (on ? " on" : " off");
    },
    /** Place the camera at eye (3,) looking at target (3,), world m; stops the chase. */
    look(eye, target) { mode = "free"; look(eye, target, false); },
    /** Move the camera to a preset (D.views' names) or follow the swarm ("chase", "top"). */
    view(name) {
      if (!(name in D.follow) && !(name in D.views)) throw new Error("no view " + name);
      mode = name;
      if (name in D.views) look(D.views[name][0], D.views[name][1], false);
    },
  };
  window.swarmView = api;
  for (const name of Object.keys(D.views)) {
    add(name, () => { mode = name; look(D.views[name][0], D.views[name][1], true); }, "camera: " + name);
  }
  add("chase", () => { mode = "chase"; }, "camera: follow the swarm from behind");
  add("top", () => { mode = "top"; }, "camera: follow the swarm from above");
  for (const node of Object.keys(hidden)) {
    const name = node.slice(1);
    layerButtons[node] = add(name + " on", () => api.layer(name, hidden[node]), "show or hide the " + name);
  }
  const tick = () => {
    const props = hudProps();
    if (props.text !== undefined) hud.textContent = D.name + "   " + props.text;
    const pose = window.__viserMutable && window.__viserMutable.nodePoseData &&
      window.__viserMutable.nodePoseData[D.hud];
    const at = (pose && pose.position) || props.position;
    if (mode in D.follow && at) {
      const target = [at[0], at[1], at[2] - 1.0], off = D.follow[mode];
      look([target[0] + off[0], target[1] + off[1], target[2] + off[2]], target, false);
    }
    hook();
    requestAnimationFrame(tick);
  };
  /* viser sets each node's visibility in its frame loop, before rendering: a hidden layer is
     switched off in the scene's onBeforeRender, which three.js calls after that and before it
     collects what to draw */
  let hooked = null;
  const hook = () => {
    const scene = window.__viserMutable && window.__viserMutable.scene;
    if (!scene || scene === hooked) return;
    const before = scene.onBeforeRender;
    scene.onBeforeRender = function (...args) {
      const refs = window.__viserMutable.nodeRefFromName;
      for (const name of Object.keys(hidden)) {
        if (hidden[name] && refs[name]) refs[name].visible = false;
      }
      return before.apply(this, args);
    };
    hooked = scene;
  };
  const start = () => {
    document.body.appendChild(hud);
    document.body.appendChild(bar);
    requestAnimationFrame(tick);
  };
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
