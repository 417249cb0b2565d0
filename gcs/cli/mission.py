"""`asmc-gcs mission upload FILE.plan | download [FILE.plan] | clear | start`: the vehicle's mission through its
bridge (cmd/mission_upload, mission_download, mission_clear, mission_start; asmc_link/bridge/mission.py), files in
QGroundControl's .plan format (gcs/station/plan.py). A bad file is one line naming the item and field, exit 2; a
refused item is the vehicle's MAV_MISSION_RESULT and reason, exit 1; exit statuses otherwise as the other vehicle
commands (gcs/cli/vehicle.py)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gcs.cli.vehicle import (
    EPILOG,
    EXIT_USAGE,
    VehicleCommandError,
    _add_wait,
    add_bus_args,
    cmd_mission_start,
    emit,
    ground_station,
    pick_vehicle,
)


def add_mission(sub) -> None:
    p = sub.add_parser("mission", help="upload, download, clear or start the vehicle's mission (.plan files)",
                       description=__doc__, epilog=EPILOG)
    ms = p.add_subparsers(dest="mission_command", metavar="ACTION", required=True)
    pu = ms.add_parser("upload", help="upload a QGroundControl .plan (MISSION_COUNT / MISSION_ITEM_INT)",
                       epilog=EPILOG)
    pu.add_argument("plan", metavar="FILE.plan")
    add_bus_args(pu)
    pu.set_defaults(func=cmd_upload)
    pd = ms.add_parser("download", help="the vehicle's mission, as a .plan (to FILE, else to stdout)", epilog=EPILOG)
    pd.add_argument("plan", metavar="FILE.plan", nargs="?")
    add_bus_args(pd)
    pd.set_defaults(func=cmd_download)
    pc = ms.add_parser("clear", help="clear the vehicle's mission (MISSION_CLEAR_ALL)", epilog=EPILOG)
    add_bus_args(pc)
    pc.set_defaults(func=cmd_clear)
    ps = ms.add_parser("start", help="fly the uploaded mission (MAV_CMD_MISSION_START; none uploaded: the "
                       "scenario's schedule)", epilog=EPILOG)
    _add_wait(ps, "the vehicle reports \"Mission complete\"", 300.0)
    add_bus_args(ps)
    ps.set_defaults(func=cmd_mission_start)


def cmd_upload(args: argparse.Namespace) -> int:
    from gcs.station.plan import PlanError, read_plan, upload_plan

    try:
        read_plan(args.plan)  # a bad file is refused before the bus is opened
    except PlanError as e:
        raise VehicleCommandError(str(e), EXIT_USAGE, kind="bad_plan") from None
    with ground_station(args) as gs:
        v = pick_vehicle(gs, args)
        reply = upload_plan(gs, v, args.plan, timeout=args.timeout)
    emit(args, {"vehicle": v, "command": "mission_upload", "reply": reply},
         f"{v}: mission upload {reply.get('result_name')}: {reply['items']} items from {args.plan}")
    return 0


def cmd_download(args: argparse.Namespace) -> int:
    from gcs.station.plan import plan_document

    if args.plan:
        parent = Path(args.plan).resolve().parent
        if not parent.is_dir():
            raise VehicleCommandError(f"{args.plan}: directory {parent} does not exist", EXIT_USAGE)
    with ground_station(args) as gs:
        v = pick_vehicle(gs, args)
        reply = gs.command(v, "mission_download", timeout=args.timeout)
    doc = plan_document(reply["items"], reply["home"])  # plannedHomePosition: the vehicle's HOME_POSITION
    text = json.dumps(doc, indent=2)
    if args.plan:
        try:
            Path(args.plan).write_text(text + "\n")
        except OSError as e:
            raise VehicleCommandError(f"{args.plan}: cannot write: {e.strerror or e}") from None
        emit(args, {"vehicle": v, "command": "mission_download", "count": reply["count"], "file": args.plan},
             f"{v}: mission download: {reply['count']} items to {args.plan}")
    elif args.json:
        emit(args, {"vehicle": v, "command": "mission_download", "count": reply["count"], "plan": doc}, None)
    else:
        print(text, flush=True)
    return 0


def cmd_clear(args: argparse.Namespace) -> int:
    with ground_station(args) as gs:
        v = pick_vehicle(gs, args)
        reply = gs.command(v, "mission_clear", timeout=args.timeout)
    emit(args, {"vehicle": v, "command": "mission_clear", "reply": reply},
         f"{v}: mission clear {reply.get('result_name')}")
    return 0
