"""Simulation: offscreen rendering now; the MuJoCo world, controllers and episodes as they arrive."""

from regrasp.sim.render import MeshRenderer, RenderFrame, RenderMesh, RenderResult, look_at

__all__ = ["MeshRenderer", "RenderFrame", "RenderMesh", "RenderResult", "look_at"]
