"""Fly a robustness campaign: every combination of designs and factors in a campaign
file, one in-process closed-loop flight each, on Dask.  Without --scheduler a
LocalCluster of --workers processes starts on this machine (nothing to install
or start); with --scheduler tcp://HOST:8786 the same campaign runs on an existing
Dask cluster whose workers have quadpilot installed.

Writes to --out: results.parquet (or .csv), one row per case with every factor
and metric, saved batch by batch so an interrupted campaign loses nothing
(--resume then flies only the missing cases); summary.md with the pass fraction
per design, the worst cases and the `quadpilot simulate` command that reproduces
each alone; error_vs_factors.png and passfail_map.png; designs/ (gain files of
designs given as options); workers.json (per worker: warm-up, cases).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from quadpilot.campaign import spec as campaign_spec
from quadpilot.commands.common import positive_int

HELP = "fly a robustness campaign (designs × factors) on Dask and summarize it"


def _factor_help() -> str:
    lines = ["factors (default):"]
    lines += [
        f"  {n:<20} {f.help} ({json.dumps(f.default)})" for n, f in campaign_spec.FACTORS.items()
    ]
    return "\n".join(lines) + "\n"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = campaign_spec.__doc__ + "\n" + _factor_help()
    p.add_argument("spec", type=Path, metavar="SPEC.toml", help="the campaign file")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://127.0.0.1:8786 (default: "
                        "start a LocalCluster here)")  # fmt: skip
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="LocalCluster worker processes (default: one per core)")  # fmt: skip
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output directory (default: out/campaign-<spec name>)")  # fmt: skip
    p.add_argument("--resume", action="store_true",
                   help="keep the results in --out; fly only the cases missing there")  # fmt: skip
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet",
                   help="results table format (default: parquet)")  # fmt: skip
    p.add_argument("--batch-size", type=positive_int, metavar="N",
                   help="cases per Dask task (default: about four tasks per worker, at most 64 "
                        "cases)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args) -> int:
    from quadpilot.campaign.cases import shown_path
    from quadpilot.campaign.engine import CampaignError, run_campaign
    from quadpilot.campaign.spec import SpecError, load_spec
    from quadpilot.campaign.summary import summarize, write_summary
    from quadpilot.errors import UserError

    if args.scheduler and args.workers:
        raise UserError("--workers sizes the embedded LocalCluster; it cannot go with --scheduler")
    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        raise UserError(str(exc)) from None
    out = args.out or Path("out") / f"campaign-{spec.name}"
    try:
        done = run_campaign(
            spec, out_dir=out, scheduler=args.scheduler, n_workers=args.workers,
            resume=args.resume, fmt=args.format, batch_size=args.batch_size,
            progress=not args.no_progress,
        )  # fmt: skip
    except (SpecError, CampaignError) as exc:
        raise UserError(str(exc)) from None
    except KeyboardInterrupt:
        print(f"quadpilot campaign: finished cases are saved in {out}; --resume flies the rest",
              file=sys.stderr)  # fmt: skip
        raise
    command = ["quadpilot", "campaign", shown_path(args.spec), "--out", shown_path(out)]
    if args.format != "parquet":
        command += ["--format", args.format]
    summary = write_summary(out, spec, done.designs, done.cases, done.rows, shlex.join(command))
    if done.workers:
        (out / "workers.json").write_text(json.dumps(done.workers, indent=1) + "\n")
    where = f" on {len(done.workers)} workers" if done.flown else ""
    print(
        f"campaign {spec.name}: {len(done.cases)} cases, {done.flown} flown now{where} "
        f"({len(done.cases) - done.flown} already in the table)"
    )
    for s in summarize(spec, done.designs, done.cases, done.rows):
        print(f"  {s.design.name}: {s.passed}/{s.cases} pass ({s.pass_fraction:.1%})")
    print(f"table: {done.table_path}\nsummary: {summary}")
    return 0
