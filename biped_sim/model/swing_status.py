"""Status and guard codes of one swing phase: what :func:`biped_sim.model.integrator.integrate_to_guard`
returns and takes, shared with its compiled kernels (:mod:`biped_sim.model.dop853`) without
importing them."""
from __future__ import annotations

STRIKE, FELL_BACK, TIMEOUT, NOT_FINITE, HIP_DOWN, START_PAST_GUARD = range(6)
#: guard codes of the kernel, in the order of :data:`biped_sim.model.params.GUARDS`
GUARD_FIXED, GUARD_FOOT = 0, 1
STATUS_TEXT = {
    STRIKE: "heel strike",
    FELL_BACK: "the stance leg stopped before midstance and fell back",
    TIMEOUT: "no heel strike within the time bound",
    NOT_FINITE: "the state became non-finite",
    HIP_DOWN: "the stance leg reached the ground (|theta| >= pi/2)",
    START_PAST_GUARD: "the step starts on or past the strike surface (2 theta + beta <= 0; "
                      "with the foot-contact guard: theta <= 0)",
}
