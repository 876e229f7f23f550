"""The browser viewer of a planned scene: static page (``index.html``, ``viewer.js``, three.js under ``vendor/``)
shipped as package data, the overlay images it shows, and a small local server.

The page takes everything from its query string (all URLs relative to the page or absolute):

* ``glb``: the scene (:func:`reachgrasp.export.scene_glb`);
* ``result``: the :class:`~reachgrasp.models.PlanResult` JSON, or a document holding it under ``"result"`` (the
  grasp list: rank, epsilon, R, arm yes/no);
* ``slice``, ``slice_extent=xmin,xmax,ymin,ymax``, ``slice_z``: a reachability cross-section PNG
  (:func:`reachgrasp.viewer.overlays.reachability_slice_png`) drawn as a translucent horizontal plane (base frame,
  m; ``slice_z`` defaults to the object's height);
* ``floor``, ``floor_extent=xmin,xmax,ymin,ymax``: a base-placement heat map PNG
  (:func:`reachgrasp.base_placement.heatmap_png` with ``overlay=True``) on the floor; or ``placement``: a
  :class:`~reachgrasp.base_placement.BasePlacementResult` JSON whose ``heatmap.extent`` is used and whose bases are
  drawn as arrows. The base-placement world frame is drawn as the scene's base frame.

three.js (MIT, ``vendor/three/LICENSE``) is the npm registry's distribution, committed so the page works offline.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["STATIC_DIR", "static_dir", "THREE_VERSION"]

STATIC_DIR = Path(__file__).resolve().parent
"""Directory of ``index.html``, ``viewer.js`` and ``vendor/`` (serve it as is)."""
THREE_VERSION = "0.187.0"
"""The three.js release under ``vendor/three`` (npm package ``three``)."""


def static_dir() -> Path:
    """The viewer's static files (a directory holding ``index.html``)."""
    return STATIC_DIR
