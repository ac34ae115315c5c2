"""ilcrf-pyro: 3D indoor scenes modelled through hidden human context (ILCRF)."""

from ilcrf_pyro.scene import Scene, SceneError, SceneObject, Surface

__version__ = "0.1.0"

__all__ = ["Scene", "SceneError", "SceneObject", "Surface", "__version__"]
