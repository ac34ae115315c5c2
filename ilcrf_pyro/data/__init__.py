"""Data sources, all in the project's one coordinate convention (metres, z up).

- :func:`load_thor` - the 195 artist-designed AI2-THOR scenes (shipped in the
  ``procthor`` package), as :class:`~ilcrf_pyro.Scene` objects.
- :func:`load_cornell` - the real Cornell RGB-D segment features (home, office).
- :func:`make_synthetic` - procedural rooms that need no files: the default.
"""

from ilcrf_pyro.data.cornell import CornellDataset, CornellScene, load_cornell
from ilcrf_pyro.data.summary import summarize_scenes
from ilcrf_pyro.data.synthetic import make_synthetic
from ilcrf_pyro.data.thor import load_thor

__all__ = [
    "CornellDataset",
    "CornellScene",
    "load_cornell",
    "load_thor",
    "make_synthetic",
    "summarize_scenes",
]
