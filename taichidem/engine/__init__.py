"""The engine: Taichi fields and kernels for one compile-time description (model.Config).

  layout      the declarative field table (roles, shapes) and the error bitmask
  fields      the fields, their device-side backup, packed transfers to numpy
  neighbours  cell sort and Verlet lists with contact history carried over
  pairs       the pair loop: geometry, the physics laws called, accumulation
  integrate   time integration and the step's guards
  paths       the serial, team and parallel kernels (no physics)

`make_kernels` only wires them together.
"""
from . import integrate, layout, neighbours, pairs, paths
from .fields import Fields

PATHS = ("serial", "team", "parallel")


def make_kernels(cfg, f: Fields):
    """Compile the kernels of one Config over its Fields: run_serial(steps, dt), run_team(steps,
    dt), run_parallel(dt)."""
    return paths.make(cfg, f, neighbours.make(cfg, f), pairs.make(cfg, f), integrate.make(cfg, f))


__all__ = ["Fields", "PATHS", "layout", "make_kernels"]
