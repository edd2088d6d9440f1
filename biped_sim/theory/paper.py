"""The numbers printed in the paper's section 4, as data records.

Each record: the quantity (a key of :meth:`biped_sim.theory.closed_form.Theory.to_json`), the printed
value, the tolerance the printed digits allow (half a unit in the last printed place), the
place it is printed, and -- where our closed form does not reproduce it -- the verdict with
its evidence. A misprint is marked here, in place, never deleted. Tests
(``tests/test_paper_values.py``) and ``biped-walk theory`` both read this table.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class Printed:
    quantity: str
    printed: float
    tolerance: float
    source: str
    misprint: Optional[str] = None     # None: we reproduce it to the printed digits


PAPER_VALUES = (
    Printed("x01", -0.2083, 5e-5, "sec. 4, (x01, y01) = (-0.2083, 0.1919)"),
    Printed("y01", 0.1919, 5e-5, "sec. 4, (x01, y01) = (-0.2083, 0.1919)",
            misprint="sign: (14) gives y01 = x01 cos(beta) = -0.19188 < 0 because x01 < 0; the "
                     "printed left side of (17), -0.2526, is only near our -0.2531 with y01 < 0 "
                     "(with +0.1919 it would be -0.637)"),
    Printed("tau01", 3.8940, 5e-5, "sec. 4, tau01 = 3.8940",
            misprint="not reproduced: (11) at x01 = -0.2083247 gives 3.892834 (rel. diff. 3e-4). "
                     "(11) is ill-conditioned here (d tau/d x01 = 117.7): the printed value needs "
                     "x01 = -0.208315, which still rounds to the printed -0.2083"),
    Printed("a1", 119.7092, 5e-5, "sec. 4 and Theorem 2, a1 = 119.7092"),
    Printed("cond17_lhs", -0.2526, 5e-5, "sec. 4, left side of (17) = -0.2526",
            misprint="not reproduced: (17) at our x01, y01, tau01 gives -0.253051; the printed "
                     "tau01 = 3.8940 would give -0.253455, so no consistent input reproduces it"),
    Printed("cond17_rhs", -0.2083, 5e-5, "sec. 4, right side of (17) = -0.2083"),
    Printed("cond16_lhs", -0.0133, 5e-5, "sec. 4, left side of (16) = -0.0133",
            misprint="not reproduced: the left side of (16) is 2 x01 + beta = -0.016649; -0.0133 "
                     "would need x01 = -0.20665, contradicting the printed x01 = -0.2083"),
)


def by_quantity() -> dict[str, Printed]:
    return {p.quantity: p for p in PAPER_VALUES}
