"""Objects the person and the robot carry together (Case III's panel)."""

from __future__ import annotations

from dataclasses import dataclass

from phri_intent.operator.subjects import check_range


@dataclass(frozen=True)
class CarriedObject:
    """An object co-carried by the robot (rigidly, at the F/T sensor) and the person.

    Attributes:
        name: Registry name.
        mass: Mass (kg); the sensor measures its inertial force ``-mass * xdd``. Keep it
            below the robot's impedance inertia, since the simulator feeds back the last
            step's acceleration.
        size: Length and width of the object (m).
        grasp_offset: Distance from the sensor to where the person holds it (m).
        transmission_tau: Time constant of the first-order lag with which the hand force
            reaches the sensor through the object's compliance (s).
        stiffness_scale: Factor on the person's K_h and C_h when holding the object instead
            of the handle at the tip.
    """

    name: str
    mass: float
    size: tuple[float, float]
    grasp_offset: float
    transmission_tau: float
    stiffness_scale: float

    def __post_init__(self) -> None:
        owner = f"CarriedObject({self.name!r})"
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"CarriedObject.name must be a non-empty string, got {self.name!r}")
        object.__setattr__(self, "mass", check_range(owner, "mass", self.mass, 0.0, 50.0, "kg"))
        size = tuple(self.size)
        if len(size) != 2:
            raise ValueError(f"{owner}.size must be (length, width) in m, got {self.size!r}")
        object.__setattr__(
            self,
            "size",
            tuple(check_range(owner, "size", v, 1e-3, 10.0, "m") for v in size),
        )
        for key, lo, hi, unit in (
            ("grasp_offset", 0.0, 10.0, "m"),
            ("transmission_tau", 0.0, 2.0, "s"),
            ("stiffness_scale", 0.01, 2.0, ""),
        ):
            object.__setattr__(self, key, check_range(owner, key, getattr(self, key), lo, hi, unit))


#: Carried objects by name. The panel of Case III (106 x 82 cm): an aluminium composite
#: sheet of about 3 kg, held by the person at its far edge.
OBJECTS: dict[str, CarriedObject] = {
    "panel": CarriedObject(
        name="panel",
        mass=3.0,
        size=(1.06, 0.82),
        grasp_offset=1.06,
        transmission_tau=0.12,
        stiffness_scale=0.6,
    ),
}


def get_object(name: str) -> CarriedObject:
    """The registered object ``name``; ValueError listing the names if unknown."""
    if name not in OBJECTS:
        raise ValueError(f"unknown object {name!r}; allowed: {', '.join(sorted(OBJECTS))}")
    return OBJECTS[name]
