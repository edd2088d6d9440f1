"""A recorded walk rebuilt from a bag: the one reconstruction (analysis, figures, replay checks, tests).

No rclpy: messages are decoded by :mod:`biped_sim.bag.cdr`.
"""
from __future__ import annotations

from typing import Any

from biped_sim.bag import contract
from biped_sim.bag.format import BagError
from biped_sim.bag.reader import Bag
from biped_sim.model.params import WalkerParams, specs


class WalkError(BagError):
    """A bag that holds no walk we can rebuild; ``str()`` is one user-facing line."""


def recorded_parameters(bag: Bag) -> dict[str, Any]:
    """The ``biped_walker/parameters`` record of a bag, values decoded (``{}`` when absent)."""
    return contract.decode_parameters(bag.metadata.get(contract.PARAMETERS_RECORD) or {})


def walker_parameters(bag: Bag) -> tuple[WalkerParams, dict[str, Any]]:
    """The walker parameters of the run (metadata ``biped_walker/parameters``) and the rest."""
    rec = bag.metadata.get(contract.PARAMETERS_RECORD)
    if not rec:
        raise WalkError(f"{bag.path}: no '{contract.PARAMETERS_RECORD}' metadata record, so the SI "
                            "values cannot be converted to the paper's units; accepted: bags "
                            "recorded by biped-walk run")
    names = {s["name"] for s in specs(WalkerParams)}
    walker: dict[str, Any] = {}
    other: dict[str, Any] = {}
    for k, val in recorded_parameters(bag).items():
        (walker if k in names else other)[k] = val
    try:
        return WalkerParams.from_mapping(walker), other
    except (ValueError, TypeError) as exc:
        raise WalkError(f"{bag.path}: bad '{contract.PARAMETERS_RECORD}' record: {exc}") from None
