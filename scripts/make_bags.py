"""Regenerate the reference bags in bags/ and the table in bags/README.md.

    .venv/bin/python scripts/make_bags.py [--out bags] [--domain-id 90]

Each bag is one in-process ``biped-walk run`` (simulator, controller and recorder over ROS 2
pub/sub) of a params file from msg_configs/, with the steps and rates reduced so that every
bag stays under 2 MB. Message contents are deterministic (the model and the laws are; the
sample grid is in sim time); only the recorder's log times (wall clock receive times) and the
``command``/``domain_id`` metadata differ between regenerations.

Each bag is recorded under its final file name inside a temporary folder of the output folder
and moved into place only when it is as expected, so its rosbag2 metadata
(``relative_file_paths``, ``files[].path``) names the file itself.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from biped_sim.app import run
from biped_sim.model.params_file import read_params_file, split_values
from biped_sim.app.figures import read_walk
from biped_sim.theory.closed_form import period2_points  # noqa: E402
from biped_sim.model.params import WalkerParams

MAX_BYTES = 2_000_000
RATES = dict(publish_rate=30.0, marker_rate=5.0)

# file, params file, overrides (params-file keys), expected outcome, what it shows
BAGS = [
    ("period1_a117.mcap", "msg_configs/paper_period1.yaml", dict(steps=300),
     "walks all 300 steps",
     "the paper's period-1 gait (Figs 6-7): linear plant, exact law, a = 117; x_k -> x01 = "
     "-0.20832 with multiplier -0.977"),
    ("a120_falls.mcap", "msg_configs/paper_period2_a120.yaml", dict(steps=300),
     "falls at step 161",
     "the paper's period-2 case a = 120 (Figs 9-10): x_k wanders near (22)'s orbit, whose point "
     "x03 = -0.19501 > -beta/2 cannot pass midstance; no torque exists for step 161"),
    ("paper_law_linear.mcap", "msg_configs/paper_law_linear.yaml", dict(steps=50),
     "falls at step 13",
     "(12) as printed, from the measured start, on the linear plant: the theta0 direction grows "
     "by -17.17 per step from round-off; the stance leg falls back at step 13"),
    ("cubic_a117.mcap", "msg_configs/cubic_a117.yaml", dict(steps=200),
     "walks all 200 steps",
     "the cubic plant (25) at a = 117 under the exact law (Figs 11-12): the same x_k as the "
     "linear plant, a different swing"),
    ("period2_a119_75.mcap", "msg_configs/paper_period2_a120.yaml",
     dict(steps=100, impulse_gain_a=119.75,
          x0=float(period2_points(WalkerParams(impulse_gain_a=119.75))[1])),
     "walks all 100 steps",
     "a period-2 gait that passes midstance (a1 < 119.75 < 119.7997), started on (22)'s x04 = "
     "-0.209935; the slow step swings the swing leg to gamma = 2.04 rad"),
    ("noisy_a117.mcap", "msg_configs/noisy_a117.yaml", dict(steps=300),
     "falls at step 101",
     "the period-1 gait from x01 with push-off noise sigma_p = 0.03 (seed 4; the plant applies "
     "p_k + sigma_p xi_k): falls at step 101, about its mean first-passage time 103.5; analyze "
     "reports the noise, each draw to 1e-15"),
]


def command(params_file: str, overrides: dict, bag: str, domain: int) -> str:
    flags = {"steps": "--steps", "impulse_gain_a": "--a", "x0": "--x0"}
    extra = " ".join(f"{flags[k]} {v!r}" if isinstance(v, float) else f"{flags[k]} {v}"
                     for k, v in overrides.items())
    return (f"biped-walk run --params-file {params_file} {extra} --publish-rate "
            f"{RATES['publish_rate']:g} --marker-rate {RATES['marker_rate']:g} --bag {bag} "
            f"--domain-id {domain}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(ROOT, "bags"), help="output folder (bags/)")
    ap.add_argument("--domain-id", type=int, default=90, help="first ROS domain id (default 90)")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    failed = False
    for i, (name, pfile, over, expected, what) in enumerate(BAGS):
        domain = args.domain_id + i
        values = read_params_file(os.path.join(ROOT, pfile))
        values.update(RATES)
        values.update(over)
        params, settings = split_values(values)
        final = os.path.join(args.out, name)
        # the final base name in a temporary folder on the same file system: the bag's
        # serialized_metadata names the file it is (SequentialWriter: strip_parent_path)
        tmp_dir = tempfile.mkdtemp(prefix=f".{name}.", dir=args.out)
        tmp = os.path.join(tmp_dir, name)
        report = run.run(params, settings, bag=tmp, domain_id=domain, progress=False)
        w = read_walk(tmp)
        size = os.path.getsize(tmp)
        ok = w.outcome == expected and size < MAX_BYTES
        if ok:
            os.replace(tmp, final)
            shutil.rmtree(tmp_dir)
        else:
            failed = True
            sys.stderr.write(f"make_bags: {name}: got '{w.outcome}', {size} bytes; expected "
                             f"'{expected}' under {MAX_BYTES} bytes (left as {tmp})\n")
        rows.append((name, command(pfile, over, f"bags/{name}", domain), settings.steps,
                     w.outcome, size, w.message_count, what))
        print(f"{name}: {report.state}, {w.outcome}, {size / 1e6:.2f} MB, "
              f"{w.message_count} messages")
    write_readme(os.path.join(args.out, "README.md"), rows)
    return 1 if failed else 0


def write_readme(path: str, rows) -> None:
    lines = [
        "# Reference bags",
        "",
        "Small MCAP bags (rosbag2 layout, zstd chunks) recorded by `biped-walk run` through the ROS 2",
        "nodes: simulator, controller and recorder in one process over pub/sub. Regenerate them with",
        "`.venv/bin/python scripts/make_bags.py` (domain ids 90+, this table too). Rates are reduced",
        f"to fit 2 MB: joint_states at {RATES['publish_rate']:g} Hz and walker_markers at "
        f"{RATES['marker_rate']:g} Hz sim time.",
        "The message contents are deterministic; log times (wall-clock receive times) and the",
        "`command`/`domain_id` metadata are not. Read them with `biped-walk info BAG`,",
        "`biped-walk analyze BAG`, `biped_sim.bag.reader.open_bag` / `iter_messages`, or Foxglove.",
        "",
        "The outcome column is checked against the bags by `tests/unit/test_figures.py`.",
        "",
        "| file | command | steps | outcome | size | messages | what it shows |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, cmd, steps, outcome, size, n, what in rows:
        lines.append(f"| `{name}` | `{cmd}` | {steps} | {outcome} | {size / 1e6:.2f} MB | {n} | "
                     f"{what} |")
    lines.append("")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(lines))


if __name__ == "__main__":
    raise SystemExit(main())
