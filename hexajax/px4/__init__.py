"""PX4 in the loop: PX4's multicopter attitude/rate control and control allocation as the
``px4`` controller kind (``hexajax.px4.controller``), its parameters (``hexajax.px4.gains``),
QGroundControl ``.params`` files both ways (``hexajax.px4.params``) and the Typhoon H480 of
PX4's simulation as a vehicle preset (``hexajax.px4.typhoon``). docs/px4.md has the sources."""

from hexajax.px4.controller import PX4, Airframe
from hexajax.px4.gains import PX4_FREE, PX4Gains

__all__ = ["PX4", "PX4_FREE", "Airframe", "PX4Gains"]
