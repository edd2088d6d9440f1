"""Params files: the standard ROS 2 ``/**: ros__parameters:`` YAML, read into the one table.

``--ros-args --params-file FILE`` reads the same files; here they are merged over every node
section, checked against :class:`~biped_sim.model.params.WalkerParams` and
:class:`~biped_sim.model.params.RunSettings`, and split into the two. Pure: PyYAML only.
"""
from __future__ import annotations

from typing import Any

import yaml

from biped_sim.model.params import RunSettings, WalkerParams, specs


class ParamsFileError(ValueError):
    """A params file that cannot be used; ``str()`` is one line naming the file and the problem."""


def read_params_file(path: str) -> dict[str, Any]:
    """The ``ros__parameters`` of every node section of a params file, merged, validated."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except OSError as exc:
        raise ParamsFileError(f"params file {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ParamsFileError(f"params file {path}: not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict) or not doc:
        raise ParamsFileError(f"params file {path}: expected `<node or /**>: ros__parameters: {{...}}`")
    merged: dict[str, Any] = {}
    for node, section in doc.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ParamsFileError(f"params file {path}: section {node!r} has no ros__parameters mapping")
        merged.update(section["ros__parameters"])
    merged.pop("use_sim_time", None)
    merged.pop("wait_for", None)
    known = {s["name"] for s in specs(WalkerParams)} | {s["name"] for s in specs(RunSettings)}
    unknown = sorted(set(merged) - known)
    if unknown:
        raise ParamsFileError(f"params file {path}: unknown parameter(s) {', '.join(unknown)}; "
                       f"accepted: {', '.join(sorted(known))}")
    return merged


def split_values(values: dict[str, Any]) -> tuple[WalkerParams, RunSettings]:
    walker = {k: v for k, v in values.items() if k in {s["name"] for s in specs(WalkerParams)}}
    run = {k: v for k, v in values.items() if k in {s["name"] for s in specs(RunSettings)}}
    return WalkerParams.from_mapping(walker), RunSettings.from_mapping(run)
