"""Off-screen OpenGL back-end: EGL or OSMesa, chosen before MuJoCo is imported.

``MUJOCO_GL`` is read once, when ``mujoco`` is first imported, so :func:`select_gl` probes each
back-end in a child process (once per process: a session's second video does not probe again)
and sets the variable in this one. Nothing here imports MuJoCo.
"""

from __future__ import annotations

import os
import subprocess
import sys
from functools import cache

__all__ = ["GLError", "select_gl", "without_gl"]


class GLError(RuntimeError):
    """No off-screen OpenGL back-end works; the message says what to install."""


@cache
def _probe(backend: str) -> bool:
    """Whether ``backend`` renders a frame, tried in a child process (0.5 s) once per process."""
    code = (
        "import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"1\"/></worldbody></mujoco>');"
        "r = mujoco.Renderer(m, 8, 8); r.update_scene(mujoco.MjData(m)); r.render()"
    )
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def without_gl() -> None:
    """This process renders nothing: MuJoCo loads no GL back-end (``MUJOCO_GL=disable``; GLFW's
    import is 0.07 s of every ``swarm run``), unless the user's ``MUJOCO_GL`` says otherwise or
    MuJoCo is loaded already."""
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "disable")


def select_gl(choice: str = "auto") -> str:
    """Set MUJOCO_GL (before mujoco is imported) to a back-end that works here."""
    if choice not in ("auto", "egl", "osmesa"):
        raise GLError(f"--gl {choice!r}: choose auto, egl or osmesa")
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL") not in (None, choice) and choice != "auto":
        raise GLError(
            f"mujoco was imported before the GL back-end was chosen (MUJOCO_GL={os.environ.get('MUJOCO_GL')})"
        )
    for b in ("egl", "osmesa") if choice == "auto" else (choice,):
        if _probe(b):
            os.environ["MUJOCO_GL"] = b
            os.environ["PYOPENGL_PLATFORM"] = b
            return b
    hint = {
        "egl": "libegl1 and a Mesa EGL driver (Debian: apt-get install libegl1 libegl-mesa0)",
        "osmesa": "OSMesa (Debian: apt-get install libosmesa6)",
    }
    need = " or ".join(hint[b] for b in (("egl", "osmesa") if choice == "auto" else (choice,)))
    raise GLError(f"no off-screen OpenGL back-end works ({choice}); install {need}")
