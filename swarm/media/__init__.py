"""Media: off-screen video (EGL or OSMesa), figures and the interactive 3-D view, made from runs.

gl          choose the GL back-end before MuJoCo is imported
camera      where the views stand, frame after frame (pure geometry)
painter     one video frame: the cameras' views, the overlay geometry and the text
render      video of a scenario run, written with imageio
visibility  what each view showed: drones visible, bounding box in frame
plots       figures of a run's log (matplotlib)
replay      a run's motion at the display rate, read from its folder (the 3-D view's data)
scene3d     the 3-D scene in a viser server: corridor, drones, targets, graph, trails, contacts
view        the replay as one offline HTML file (``swarm view``) and the live view (``--view``)
view.js     the replay page's heads-up line, camera presets, switches and ``window.swarmView``
"""
