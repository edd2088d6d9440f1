"""``biped-walk run``: walk through the ROS 2 nodes (simulator, controller, recorder) over
pub/sub (:mod:`biped_sim.app.run`)."""
from __future__ import annotations

import argparse
from typing import Any

from biped_sim.app.cli.common import (add_command, add_param_flags, domain_id_type, table_args,
                                      usage_error)
from biped_sim.app.cliutil import domain_from_env, json_text, parse_endpoint
from biped_sim.app.run import INPUT_ERRORS, format_report, run
from biped_sim.bag import contract
from biped_sim.model.params import RunSettings
from biped_sim.model.params_file import read_params_file, split_values
from biped_sim.ros.discovery import add_discovery_arguments, apply_discovery

NAME = "run"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``run``: walker and run-settings flags, params file, bag, processes, domain id,
    compression, progress, ``--json``."""
    parser = add_command(sub, NAME, "walk through the ROS 2 nodes (simulator, controller, "
                         "recorder) over pub/sub", noise=True)
    add_param_flags(parser, RunSettings, "run settings (the simulator node's parameters)")
    parser.add_argument("--params-file", metavar="YAML", help="a ros__parameters file "
                        "(msg_configs/); flags given on the command line override it")
    parser.add_argument("--bag", metavar="PATH.mcap", help="record every topic to this MCAP file "
                        "(never an existing one, unless --overwrite)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the --bag file if it exists (default: refuse it, exit 2, "
                        "before any node starts)")
    parser.add_argument("--foxglove", metavar="[HOST:]PORT", default=None,
                        help="serve the walk live to Foxglove (WebSocket, foxglove-sdk) on "
                        "HOST:PORT (default host 127.0.0.1; port 0: a free one, logged); the "
                        "walk waits for the bridge, so it has every message from step 0 (the sample "
                        "streams thinned to --relay-rate, the view's own limit is lower)")
    parser.add_argument("--processes", action="store_true",
                        help="simulator and controller as separate OS processes over DDS")
    parser.add_argument("--domain-id", type=domain_id_type, default=None,
                        help="ROS_DOMAIN_ID for the run (default: $ROS_DOMAIN_ID or 0)")
    add_discovery_arguments(parser)
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                        help="MCAP chunk compression (default zstd, as rosbag2)")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar on stderr (default: when stderr is a terminal)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser


def main(args: argparse.Namespace) -> int:
    """Run the walk; print the report. Exit code: the report's (0 done, 3 fell, 1 otherwise,
    130/143 on SIGINT/SIGTERM), 2 for a bad input (one line on stderr)."""
    try:
        values = read_params_file(args.params_file, contract.STACK_NODES) if args.params_file else {}
        values.update(table_args(args))
        values.update(table_args(args, RunSettings))
        params, settings = split_values(values)
        domain = domain_from_env() if args.domain_id is None else args.domain_id
        apply_discovery(args.discovery, args.static_peers)
        foxglove = parse_endpoint(args.foxglove) if args.foxglove is not None else None
        report = run(params, settings, bag=args.bag, processes=args.processes, domain_id=domain,
                     progress=args.progress, compression=args.compression,
                     overwrite=args.overwrite, foxglove=foxglove,
                     hang_exit_code=1 if getattr(args, "console", False) else None)
    except INPUT_ERRORS as exc:
        return usage_error(exc, "biped-walk run")
    if args.json:
        print(json_text(report.to_json(), indent=2))
    else:
        print(format_report(report))
    return report.exit_code
