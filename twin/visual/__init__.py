"""What the twin looks like: geom meshes (:mod:`~twin.visual.geometry`), offscreen video
(:mod:`~twin.visual.render`) and the Viser web viewer (:mod:`~twin.visual.viewer`, with the
robot scene and camera fit in :mod:`~twin.visual.scene`, result folders as cases in
:mod:`~twin.visual.results` and live simulation on the loop stepper in :mod:`~twin.visual.live`)."""
