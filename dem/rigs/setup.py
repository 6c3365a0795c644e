"""What a rig builder hands to the runner."""

from dataclasses import dataclass, field


@dataclass
class RigSetup:
    """A built rig, ready to run.

    Attributes
    ----------
    sim : dem.simulation.Simulation
    pourers : list of dem.rigs.pouring.Pourer
        In pouring order (one per layer for the layered bucket).
    camera : dem.render.Camera
        The screenshot's view (through the transparent wall).
    s_range : (float, float)
        The measuring window along the camera's right axis (m from its centre): ROI of
        the image and range of the position fit.
    aor_kind : {"ledge", "heap"} or None
    walls : dict
        Builder ids of the walls by name ("door", "bucket", ...).
    struck : list of int
        Bodies the rig took out (strike-off, spill before the tilt).
    info : dict
        Rig-specific numbers for the result (volumes, masses, ...).
    """

    sim: object
    pourers: list
    camera: object
    s_range: tuple
    aor_kind: str | None
    walls: dict = field(default_factory=dict)
    struck: list = field(default_factory=list)
    info: dict = field(default_factory=dict)
