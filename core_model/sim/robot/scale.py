"""The robot cell's one physical scale: metres per library unit, and the units that follow from it.

The cell simulates in library units (the CLEVR cube edge; LEGO: one stud pitch), like every brick world,
so the stud connections, the player's tolerances and the metrics apply unchanged. One unit is
:data:`METRES_PER_UNIT` = 0.03 m: a CLEVR cube is 3 cm, a LEGO stud pitch 3 cm (3.75 times a real brick's
8 mm), so the widest grasp the cell needs (2 units: a 2x2 plate, a 2xN LEGO brick across) is 6 cm, inside
the Panda hand's 8 cm. Time stays in seconds and mass in kilograms; then

* gravity is 9.81 m/s^2 = 9.81 / 0.03 = 327 units/s^2 (:data:`GRAVITY`);
* bricks are solid ABS, 1050 kg/m^3 = 1050 * 0.03^3 = 0.0284 kg per cubic unit (:data:`DENSITY`): a CLEVR
  cube weighs 28 g, a LEGO 2x4 brick (9.6 cubic units) 272 g;
* a force of F newtons is F / 0.03 kg unit/s^2 (:func:`newton`), a torque of T N m is T / 0.03^2
  kg unit^2/s^2 (:func:`newton_metre`).
"""

from __future__ import annotations

METRES_PER_UNIT = 0.03
"""Metres per library unit in the robot cell."""
GRAVITY_M_S2 = 9.81
ABS_DENSITY_KG_M3 = 1050.0


def gravity(scale: float = METRES_PER_UNIT) -> float:
    """Gravity in units/s^2."""
    return GRAVITY_M_S2 / scale


def density(scale: float = METRES_PER_UNIT) -> float:
    """Brick density in kg per cubic unit."""
    return ABS_DENSITY_KG_M3 * scale ** 3


def newton(force_n: float, scale: float = METRES_PER_UNIT) -> float:
    """A force in newtons as kg unit / s^2."""
    return force_n / scale


def newton_metre(torque_nm: float, scale: float = METRES_PER_UNIT) -> float:
    """A torque in N m as kg unit^2 / s^2."""
    return torque_nm / scale ** 2


GRAVITY = gravity()
DENSITY = density()
