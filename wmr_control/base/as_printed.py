"""The paper's equations as printed, where docs/errata.md corrects them.

Each flag turns one correction off, in the one implementation of the block it belongs to (the
plant's kernels, the FBL law's kernel), so ``wmr paper`` can show what the printed equation
would have done next to the corrected one. They are not parameters: no ROS parameter, params
file, ``--set`` key or node reaches them (every value that passes validation must be safe to
simulate, and these are not), and everything but ``wmr paper``'s demonstrations runs with
:attr:`AsPrinted.NONE`.
"""

from __future__ import annotations

import enum


class AsPrinted(enum.IntFlag):
    """Printed equations to use instead of their corrections (docs/errata.md)."""

    NONE = 0
    #: eq. 5-6: ``+ K_t K_e / (L_a s + R_a) omega_m``: the back-EMF adds to the applied voltage
    EQ5_BACK_EMF = 1
    #: eq. 5-6: ``- T_s`` subtracted always, as a constant torque (no stick-slip): a shaft at
    #: rest with no voltage is driven backwards by it
    EQ5_STICTION = 2
    #: eq. 6: the left motor's quadratic factor copied from eq. 5, ``(w_l^2 - w_r w_l)`` instead
    #: of ``(w_r^2 - w_r w_l)``
    EQ6_QUADRATIC = 4
    #: eq. 8: ``tan^-1(e_y / e_x)`` instead of ``atan2(e_y, e_x)``: off by pi wherever the
    #: carrot is behind the robot along x (``e_x < 0``)
    EQ8_ATAN = 8
    #: eq. 9-12: divided by ``e_l`` and ``e_l^2`` instead of ``d`` and ``d^2``: singular at the
    #: equilibrium ``e_l = 0``
    EQ9_12_E_L = 16
