"""The paper's printed section-4 values, one record each, against our closed forms.

A record with ``misprint`` set is one we do not reproduce: the test then checks the evidence
that the record states (our value differs from the print by more than its digits allow, and
the stated explanation holds), so a misprint stays marked in place, never deleted.
"""
import math

import pytest

from biped_sim.theory.paper import PAPER_VALUES
from biped_sim.model.params import WalkerParams
from biped_sim.theory.closed_form import step_time, theory

TH = theory(WalkerParams()).to_json()


@pytest.mark.parametrize("rec", [r for r in PAPER_VALUES if r.misprint is None],
                         ids=lambda r: r.quantity)
def test_printed_value_reproduced_to_printed_digits(rec):
    assert abs(TH[rec.quantity] - rec.printed) <= rec.tolerance, (rec, TH[rec.quantity])


@pytest.mark.parametrize("rec", [r for r in PAPER_VALUES if r.misprint is not None],
                         ids=lambda r: r.quantity)
def test_misprint_is_really_not_reproduced(rec):
    assert abs(TH[rec.quantity] - rec.printed) > rec.tolerance, (rec, TH[rec.quantity])


def test_y01_sign_misprint_evidence():
    # (14): y01 = x01 cos(beta) and x01 < 0, so y01 < 0; |y01| matches the printed digits.
    assert TH["y01"] < 0 and abs(abs(TH["y01"]) - 0.1919) <= 5e-5
    # the printed left side of (17) (-0.2526) is within 1e-3 of ours only with y01 < 0
    beta, x, tau = 0.4, TH["x01"], TH["tau01"]
    lhs_plus = -3 * beta * math.sin(tau) / (2 * (math.cos(tau) - 1)) - 0.1919 + x
    assert abs(TH["cond17_lhs"] - (-0.2526)) < 1e-3 and abs(lhs_plus - (-0.2526)) > 0.3


def test_tau01_misprint_evidence():
    beta = 0.4
    x_needed = -0.208315           # the x01 the printed tau01 = 3.8940 needs
    assert abs(step_time(x_needed, beta) - 3.8940) < 2e-4
    assert round(x_needed, 4) == -0.2083
    dtau_dx = 2 / (2 * TH["x01"] - beta) - 2 / (2 * TH["x01"] + beta)
    assert abs(dtau_dx - 117.675) < 1e-3


def test_cond17_with_printed_tau_does_not_give_printed_value():
    beta, x, y, tau = 0.4, TH["x01"], TH["y01"], 3.8940
    lhs = -3 * beta * math.sin(tau) / (2 * (math.cos(tau) - 1)) - y + x
    assert abs(lhs - (-0.253455)) < 1e-6 and abs(lhs - (-0.2526)) > 5e-4


def test_cond16_misprint_evidence():
    assert abs(TH["cond16_lhs"] - (2 * TH["x01"] + 0.4)) < 1e-15
    assert abs(TH["cond16_lhs"] - (-0.016649)) < 5e-7


def test_beta_is_radians_not_degrees():
    # with beta = 0.4 deg the fixed point and a1 are far from the printed -0.2083 and 119.7092
    deg = theory(WalkerParams(strike_angle=math.radians(0.4))).to_json()
    assert abs(deg["x01"] - (-0.2083)) > 5e-3 and deg["a1"] > 3e5
    assert deg["cond17_lhs"] > deg["cond17_rhs"], "(17) would fail in degrees"
    assert abs(TH["x01"] - (-0.2083)) <= 5e-5 and abs(TH["a1"] - 119.7092) <= 5e-5
