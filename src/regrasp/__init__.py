"""regrasp: autonomous bimanual functional regrasping of novel object instances.

The pipeline of Pavlichenko et al. (Humanoids 2019) — perception, shape-space registration, supportive
grasp sampling, handover search, in-hand refinement, execution — against a MuJoCo simulation, behind
interfaces a real robot can plug into. See DESIGN.md for the architecture and the frame conventions.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
