"""Rotor layouts: arm angles and spin signs.

Arm angle ``a_i`` is measured from body +x towards body +y (counter-clockwise seen from above).
Spin sign ``s_i`` is the sign of rotor i's entry in the yaw row of Γ (eq. 9): its reaction
torque is ``+s_i d Ω_i²`` and its contribution to Ω_G of eq. (3) is ``+s_i Ω_i``.
"""

from __future__ import annotations

import numpy as np

#: Rotor 1 on +x, numbering counter-clockwise at 60° steps (paper Fig. 3, docs/physics.md §1).
HEX_ARM_ANGLES = np.deg2rad(np.arange(6) * 60.0)

LAYOUTS: dict[str, tuple[np.ndarray, np.ndarray]] = {
    # Paper's layout: rotors 1, 3, 5 with +d, 2, 4, 6 with −d.
    "PNPNPN": (HEX_ARM_ANGLES, np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])),
    # Same arms, spin signs + + − − + − (more tolerant to single failures, docs/physics.md §7).
    "PPNNPN": (HEX_ARM_ANGLES, np.array([1.0, 1.0, -1.0, -1.0, 1.0, -1.0])),
}


def layout(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(arm angles [rad], spin signs) of a named layout."""
    try:
        angles, signs = LAYOUTS[name]
    except KeyError:
        raise ValueError(
            f"layout: unknown layout {name!r}; allowed: {', '.join(LAYOUTS)}"
        ) from None
    return angles.copy(), signs.copy()


def custom_layout(arm_angles_deg, spin_signs) -> tuple[np.ndarray, np.ndarray]:
    """A generic layout from arm angles [deg] and spin signs (±1), one per rotor."""
    angles = np.deg2rad(np.asarray(arm_angles_deg, dtype=float))
    signs = np.asarray(spin_signs, dtype=float)
    if angles.ndim != 1 or angles.shape != signs.shape or angles.size < 4:
        raise ValueError("layout: arm_angles and spin_signs need one entry per rotor (at least 4)")
    if not np.all(np.abs(signs) == 1.0):
        raise ValueError("layout: spin_signs must each be +1 or -1")
    return angles, signs
