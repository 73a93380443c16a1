"""taichidem: a 2D discrete element method simulator on Taichi (see README.md)."""
from .scene import Scene, SceneError, load_scene
from .simulation import Simulation

__all__ = ["Scene", "SceneError", "Simulation", "load_scene"]
__version__ = "0.1.0"
