"""`align2act scenarios list|render|export|import`."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from ._args import nonnegative_int, output_dir, output_file, positive_int


def register(subparsers) -> None:
    p = subparsers.add_parser("scenarios", help="list, render, export and import scenarios")
    sub = p.add_subparsers(dest="scenarios_command", required=True)

    ls = sub.add_parser("list", help="print scenario ids")
    ls.add_argument("--split", default=None, help="handbuilt | builtin-test14 | builtin-train | builtin-longtail | "
                                                  "builtin-longtail-train (default: all fixed)")
    ls.add_argument("-n", type=positive_int, default=None, help="how many builtin-train (or -longtail-train) ids")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=_list)

    rd = sub.add_parser("render", help="render a scenario to PNG (or the whole log to GIF)")
    rd.add_argument("id", help="scenario id or .a2a.npz path")
    rd.add_argument("--out", required=True, type=output_file)
    rd.add_argument("--gif", action="store_true")
    rd.add_argument("--frame", type=nonnegative_int, default=None, help="frame index (default: first simulated frame)")
    rd.set_defaults(func=_render)

    ex = sub.add_parser("export", help="write a split's scenarios as .a2a.npz files")
    ex.add_argument("--split", required=True)
    ex.add_argument("-n", type=positive_int, default=None)
    ex.add_argument("--out", required=True, type=output_dir)
    ex.set_defaults(func=_export)

    im = sub.add_parser("import", help="convert real logs (ScenarioNet pickles, CommonRoad XML, nuPlan log "
                                       "databases) to .a2a.npz")
    im.add_argument("--source", required=True, choices=["scenarionet", "commonroad", "nuplan"])
    im.add_argument("paths", nargs="+", help="files; for nuplan: a data folder or .db files")
    im.add_argument("--out", required=True, type=output_dir)
    im.add_argument("--nuplan-map-root", default=os.environ.get("NUPLAN_MAPS_ROOT"),
                    help="nuplan: the maps folder (default $NUPLAN_MAPS_ROOT)")
    im.add_argument("--scenario-types", nargs="+", default=None, help="nuplan: only these scenario types")
    im.add_argument("--limit", type=positive_int, default=None, help="nuplan: at most this many scenarios")
    im.set_defaults(func=_import)


def _split_ids(args) -> list[str] | None:
    """The scenario ids of `args.split` (`args.n` of them for the open-ended training splits); None after
    reporting an error."""
    from ..scenarios.registry import list_scenarios
    try:
        open_ended = args.split in ("builtin-train", "builtin-longtail-train")
        return list_scenarios(args.split, n=args.n) if open_ended else list_scenarios(args.split)
    except ValueError as exc:
        print(f"align2act: error: --split: {exc}", file=sys.stderr)
        return None


def _list(args) -> int:
    ids = _split_ids(args)
    if ids is None:
        return 2
    print(json.dumps(ids) if args.json else "\n".join(ids))
    return 0


def _render(args) -> int:
    from ..render import render_gif, render_scenario
    from ..scenarios.registry import get_scenario
    scenario = get_scenario(args.id)  # bad input: a ValueError, reported on one line by the CLI
    out = render_gif(scenario, args.out) if args.gif else render_scenario(scenario, args.frame, args.out)
    print(out)
    return 0


def _export(args) -> int:
    from ..scenario_io import save_scenario
    from ..scenarios.registry import get_scenario
    ids = _split_ids(args)
    if ids is None:
        return 2
    out = Path(args.out)
    for sid in ids:
        save_scenario(get_scenario(sid), out / sid.replace("/", "__"))
    print(f"wrote {len(ids)} scenarios to {out}")
    return 0


def _import(args) -> int:
    try:
        from .. import importers  # noqa: F401  (another module's job; imported lazily)
    except ImportError as exc:
        print(f"error: the importers are not available ({exc})", file=sys.stderr)
        return 2
    if args.source != "nuplan":
        return _import_batch(args)
    try:
        from ..importers import import_nuplan
        written = import_nuplan(args.paths, args.nuplan_map_root, Path(args.out), args.scenario_types, args.limit)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for p in written:
        print(p)
    return 0


def _import_batch(args) -> int:
    """Every file that imports is written; each failure is one line; the summary says how many of each."""
    from ..importers import import_batch

    def unexpected(path, text):
        print(text.rstrip(), file=sys.stderr)

    try:
        report = import_batch(args.source, [Path(p) for p in args.paths], Path(args.out), on_unexpected=unexpected)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for w in report.warnings:
        print(f"warning: {w}", file=sys.stderr)
    for _, reason in report.failed:
        print(f"error: {reason}", file=sys.stderr)
    for p in report.written:
        print(p)
    print(f"import: {report.summary}", file=sys.stderr)
    return 2 if report.failed else 0
