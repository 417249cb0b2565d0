"""The analysis subcommands `compare` and `report`: argument parsing and output (work in gcs.session.compare and
gcs.analysis.report)."""

from __future__ import annotations

import argparse
import json
import os
import sys

from gcs.cli.common import CommandError, check_output_dir, integer_at_least, parse_seeds, positive


def _csv_list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def add_compare(sub) -> None:
    from gcs.session.compare import ABLATIONS, DEFAULT_CONTROLLERS, MAX_JOBS

    variants = "; ".join(f"{v.name}: {v.description}" for v in ABLATIONS)
    p = sub.add_parser(
        "compare", help="fly several controllers (or ASMC ablations) on the same scenario and seeds",
        description="Fly every controller on the same scenario, seeds, vehicle, uncertainty, disturbances and "
                    "noise through the real simulator and controller processes; write <output-dir>/<time>-"
                    "compare-<scenario>/ with one run directory per flight, metrics.json (per controller per "
                    "seed, mean and std over seeds), table.md (ours beside the paper's Table 4, ratios to "
                    "ASMC), plots/ (overlaid figures, metrics_bars.png in the layout of Fig. 18) and print "
                    f"the table. --ablations flies ASMC variants instead: {variants}.")
    p.add_argument("--scenario", default="paper-study", help="scenario name or YAML path (default paper-study)")
    p.add_argument("--controllers", type=_csv_list, default=None, metavar="A,B,...",
                   help=f"controllers to fly (default: those of {','.join(DEFAULT_CONTROLLERS)} the registry "
                        "knows; naming an unknown one is an error)")
    p.add_argument("--ablations", action="store_true", help="fly the ASMC ablation variants instead")
    p.add_argument("--pairings", action="store_true",
                   help="fly the ASMC under each saturation pairing instead (controller.saturation: tanh, hard, "
                        "paper, delivered), side by side, ratios to tanh")
    p.add_argument("--seeds", type=parse_seeds, default=[1, 2, 3], metavar="N,M,...", help="seeds (default 1,2,3)")
    p.add_argument("--vehicle", help="vehicle profile (paper, mambo)")
    p.add_argument("--duration", type=positive, help="simulated seconds per flight (default: the scenario's)")
    p.add_argument("--jobs", type=integer_at_least(1), default=MAX_JOBS,
                   help=f"flights at once (default {MAX_JOBS}; each flight is two processes)")
    p.add_argument("--output-dir", help="where the study directory goes (default runs/)")
    p.add_argument("--config", help="YAML layered over defaults and scenario")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override applied to every flight (repeatable)")
    p.add_argument("--no-plots", action="store_true", help="no figures (metrics.json and table.md only)")
    p.add_argument("--no-run-plots", action="store_true", help="only the overlaid figures, not each run's")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    from rich.console import Console

    from gcs.session import compare

    if args.jobs < 1:
        raise CommandError("--jobs must be >= 1", status=2)
    check_output_dir("--output-dir", args.output_dir)
    jobs = min(args.jobs, os.cpu_count() or 1, compare.MAX_JOBS)
    console = Console(stderr=True) if args.json else Console()
    if not console.is_terminal:  # a log file or a pipe: wide enough for the tables, not 80 columns
        console.width = max(console.width, 132)
    try:
        study = compare.plan(args.scenario, args.seeds, controllers=args.controllers, ablations=args.ablations,
                             pairings=args.pairings, overrides=args.overrides, config_file=args.config,
                             vehicle=args.vehicle,
                             duration=args.duration)
    except compare.CompareError as e:
        raise CommandError(str(e), status=e.status) from None
    for n in study.notes:
        console.print(f"note: {n}")
    console.print(f"{study.kind}: {len(study.flights)} flights ({', '.join(study.labels)} x seeds "
                  f"{','.join(map(str, study.seeds))}) on {study.scenario}, {jobs} at a time")

    def done(f, i, total):
        st = "ok" if f.result.get("status") == 0 else f"FAILED: {f.result.get('error', '')}"
        console.print(f"  [{i}/{total}] {f.label} seed {f.seed}: {st} ({f.wall_s:.1f} s)")

    result = compare.run_study(study, args.output_dir, jobs=jobs, figures=not args.no_plots,
                               run_plots=not args.no_run_plots, on_done=done)
    if args.json:
        data = result["data"]
        out = {"ok": result["status"] == 0, "status": result["status"], "dir": result["dir"],
               "files": {k: v for k, v in result["files"].items() if k != "runs"},
               **{k: data.get(k) for k in ("kind", "scenario", "vehicle_profile", "labels", "seeds", "baseline",
                                           "summary", "ratios", "wall_time_s")},
               "paper_ratios": data.get("paper", {}).get("ratios")}
        if "error" in result:
            out["error"] = result["error"]
        print(json.dumps(out, default=float))
    else:
        print_study(result["data"], console)
        console.print(f"study written to {result['dir']} (table.md, metrics.json"
                      + (", plots/" if "bars" in result["files"] else "") + f"); {result['data']['wall_time_s']:.1f} s")
    if result["status"] != 0:
        print(f"asmc-gcs compare: {result.get('error', 'failed')}", file=sys.stderr)
    return result["status"]


def print_study(data: dict, console) -> None:
    from rich.table import Table

    from gcs.session.compare import CHANNELS, EFFORT_KEYS, fmt_ms, fmt_ratio, table4_rows

    base = data["baseline"]
    paper = data["kind"] == "compare"
    t = Table(title=f"{data['kind']} · {data['scenario']} · vehicle {data['vehicle_profile']} · seeds "
                    f"{','.join(map(str, data['seeds']))}: altitude and Σ attitude errors (Table 4 metrics)")
    t.add_column("metric", no_wrap=True)
    t.add_column("controller" if paper else "variant", no_wrap=True)
    t.add_column("ours mean ± std", justify="right", no_wrap=True)
    t.add_column(f"/{base}", justify="right", no_wrap=True)
    if paper:
        t.add_column("paper", justify="right", no_wrap=True)
        t.add_column(f"paper /{base}", justify="right", no_wrap=True)
    prev = None
    for row in table4_rows(data):
        cells = list(row if paper else row[:4])
        if cells[0] == prev:
            cells[0] = ""
        else:
            prev = cells[0]
        t.add_row(*cells, end_section=False)
    console.print(t)
    e = Table(title=f"control effort on u_sat (Fig. 18 metrics), mean ± std (× {base})")
    e.add_column("metric")
    for lab in data["labels"]:
        e.add_column(lab, justify="right")
    for ch in CHANNELS:
        for k in EFFORT_KEYS:
            e.add_row(f"{ch} {k.upper()}", *[f"{fmt_ms(data['summary'][lab][ch][k])} "
                                             f"({fmt_ratio(data['ratios'][lab][ch][k])})" for lab in data["labels"]])
    console.print(e)


def add_report(sub) -> None:
    p = sub.add_parser(
        "report", help="plot the paper's figures of one or more runs (or a compare directory)",
        description="Read RUN/telemetry.csv (+ config.yaml, metrics.json) and write RUN/plots/*.png in the "
                    "paper's layout: tracking (Figs. 6-9), control inputs with their limits (Figs. 10-13), "
                    "adaptive gains (Figs. 14-17), auxiliary states delta1, and for altitude-only scenarios "
                    "altitude, u_z and Pi_z (Figs. 20-26). With several runs or a compare directory, also "
                    "overlaid figures, one line per controller.")
    p.add_argument("paths", nargs="+", metavar="RUN", help="run directories or compare directories")
    p.add_argument("--output-dir", help="where the overlaid figures go (default: COMPARE/plots, or the runs' "
                                        "common parent/overlay-plots)")
    p.add_argument("--no-run-plots", action="store_true", help="only the overlaid figures")
    p.add_argument("--json", action="store_true", help="print the files written as JSON")
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from gcs.analysis.report import ReportError, report

    check_output_dir("--output-dir", args.output_dir)
    try:
        result = report(args.paths, output_dir=args.output_dir, run_plots=not args.no_run_plots)
    except ReportError as e:
        raise CommandError(str(e)) from None
    if args.json:
        print(json.dumps({"ok": True, **result}))
    else:
        for run, files in result["runs"].items():
            print(f"{run}: {len(files)} figures in {run}/plots")
        if result["overlay"]:
            print(f"overlaid: {len(result['overlay'])} figures in {result['overlay_dir']}")
    return 0
