"""What the twin looks like: geom meshes (:mod:`~twin.visual.geometry`), offscreen video
(:mod:`~twin.visual.render`) and the Viser web viewer (:mod:`~twin.visual.viewer`)."""
