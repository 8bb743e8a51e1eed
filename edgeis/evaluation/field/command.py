"""``edgeis field``: a field deployment of devices sharing edge servers, on a virtual clock.

    edgeis field --devices 8 --mix wifi-5ghz:5,lte:3 --edge-profile agx-xavier --seconds 60
                 --systems edgeis,eaar,edgeduet,bound [--servers 2] [--ramp 1,2,4,8,16]
                 [--order arrival|need|oracle|new-content|new-content-age]
                 [--device-ms 15,9,5] [--lte-traces DIR] [--send-size auto|model|captured]
                 [--tile-qualities H,M,L] [--alone] [--first-seed N]
                 [--segmenter oracle|maskrcnn [--weights PATH]] --json out.json [--plots DIR]

Device ``i`` watches its own scene (``<dataset>:seed=N+i``, N the ``--first-seed``, 0 by default;
lengthened to the run's ``--seconds`` unless the dataset names its frames) over its own link seeded
the same; the mix is scaled to the device count and interleaved, as the live load test lays it out
(``edgeis.netem.mix``). With ``--lte-traces DIR`` (a folder of mahimahi ``*.up`` / ``*.down`` pairs)
each LTE device plays one recorded pair, from its own offset into the trace, in place of the LTE
profile's fixed rate (its delay, jitter, loss and queue stay). The edge answers with the ground
truth (``oracle``, the default) or runs the server's Mask R-CNN on each encoded frame (``--segmenter
maskrcnn``: the bundled checkpoint, or ``--weights``), its time on the virtual clock still the edge
profile's. Each system also runs with one device alone (``single_device`` in the JSON), and with
``--alone`` each device of the main run alone, on its own scene and link. The JSON: ``{"systems":
[{"name", "devices": [{"name", "network", "fps", "results_per_s", "mean_iou", "false_rate_075",
"mask_age_ms_p50", "queue_wait_ms_mean", "iou_per_age_s", "alone_mean_iou" (with ``--alone``),
...}], "mean_iou", "fairness_results", "fairness_iou", "order_gain_bound", ...}], "single_device":
{system: mean_iou}, "servers": [{"system", "server_id", "utilisation", "queue_depth_p95",
"batch_sizes", "statuses", "refusals"}], "ramp": [...], "knee": {system: count}, "config"}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from edgeis.client.config import ClientConfig
from edgeis.datasets.synthetic.source import lasting
from edgeis.evaluation.field.costs import EdgeCostModel, resolve_cost_model
from edgeis.evaluation.field.edge import FIELD_ORDERS, EdgeModel
from edgeis.evaluation.field.engine import (
    DeviceSpec,
    DeviceTiming,
    EdgeSpec,
    FieldConfig,
    FieldWorld,
)
from edgeis.evaluation.field.report import (
    device_rows,
    knee,
    server_row,
    system_summary,
)
from edgeis.evaluation.flags import (
    add_device_ms_argument,
    add_segmenter_arguments,
    add_system_arguments,
    device_timing,
    edge_model_from_args,
    systems_from_args,
)
from edgeis.evaluation.progress import Progress
from edgeis.evaluation.systems import SystemSpec, resolve_systems
from edgeis.netem import NetworkProfile, resolve_profile
from edgeis.netem.mix import MixEntry, assign_networks, parse_mix
from edgeis.netem.traces import load_mahimahi

FIELD_SYSTEMS = "edgeis,eaar,edgeduet,bound"


def lte_trace_profiles(folder: Path, count: int) -> list[NetworkProfile]:
    """``count`` LTE links on the mahimahi pairs in ``folder``: link ``j`` plays pair ``j`` mod
    the number of pairs, from an offset that spreads the links over the trace's period."""
    pairs = sorted(
        p.with_suffix("") for p in folder.glob("*.up") if p.with_suffix(".down").exists()
    )
    if not pairs:
        raise ValueError(f"--lte-traces {folder}: no mahimahi NAME.up / NAME.down pair there")
    lte = resolve_profile("lte")
    profiles = []
    for j in range(count):
        stem = pairs[j % len(pairs)]
        up, down = load_mahimahi(f"{stem}.up"), load_mahimahi(f"{stem}.down")
        share = j / count
        profiles.append(NetworkProfile(
            name=f"lte:{stem.name}",
            uplink=dataclasses.replace(lte.uplink, rate_bps=None,
                                       trace=up.starting_at(share * up.period_ms)),
            downlink=dataclasses.replace(lte.downlink, rate_bps=None,
                                         trace=down.starting_at(share * down.period_ms)),
        ))  # fmt: skip
    return profiles


def device_specs(
    count: int,
    mix: tuple[MixEntry, ...],
    dataset: str,
    lte_traces: Path | None,
    seconds: float,
    first_seed: int = 0,
) -> tuple[DeviceSpec, ...]:
    """The ``count`` devices: the mix's networks scaled to ``count`` and interleaved
    (``assign_networks``, as the live load test lays them out), device i on scene seed
    ``first_seed`` + i and a link seeded the same, with frames for ``seconds`` (``lasting``).
    The networks, and the recorded traces the LTE devices play, do not depend on the seeds: a
    run from another first seed is the same field with other scenes and link draws."""
    networks = assign_networks(mix, count)
    lte_count = networks.count("lte")
    traced = iter(lte_trace_profiles(lte_traces, lte_count)) if lte_traces and lte_count else None
    specs = []
    for i, network in enumerate(networks):
        profile = next(traced) if traced is not None and network == "lte" else None
        seed = first_seed + i
        specs.append(DeviceSpec(
            name=f"dev-{i}", source=lasting(f"{dataset}:seed={seed}", seconds), network=network,
            profile=profile or resolve_profile(network), seed=seed,
        ))  # fmt: skip
    return tuple(specs)


def run_field(config: FieldConfig) -> tuple[dict[str, object], list[dict[str, object]]]:
    """One run: its system summary and its server rows."""
    world = FieldWorld(config)
    world.run()
    seconds = max(device.duration for device in world.devices)
    summary = system_summary(config.system.name, device_rows(world))
    servers = [dict(system=config.system.name, **server_row(e, seconds))
               for e in world.edges.values()]  # fmt: skip
    return summary, servers


def add_field_arguments(parser: argparse.ArgumentParser) -> None:
    server = EdgeSpec()
    parser.add_argument("--devices", type=int, default=8, help="devices of the main run (8)")
    parser.add_argument("--mix", default="wifi-5ghz:5,lte:3",
                        help="networks as NAME:COUNT,..., scaled to the device count "
                        "(default wifi-5ghz:5,lte:3)")  # fmt: skip
    parser.add_argument("--systems", default=FIELD_SYSTEMS, help=f"default {FIELD_SYSTEMS}")
    parser.add_argument(
        "--dataset",
        default="synthetic:medium",
        help="synthetic:PRESET[:motion=M][:frames=N]; device i gets seed --first-seed + i, "
        "and frames for --seconds unless named (default synthetic:medium)",
    )
    parser.add_argument("--first-seed", type=int, default=0,
                        help="device i watches scene seed N + i over a link seeded the same "
                        "(the same networks and traces; another N is another trial of the "
                        "field) (default 0)")  # fmt: skip
    parser.add_argument("--edge-profile", default="agx-xavier",
                        help="agx-xavier | jetson-tx2 | desktop-gpu | ms:N | bench:PATH (a "
                        "bench edge JSON: its times, CIIA share and batching) (default "
                        "agx-xavier)")  # fmt: skip
    parser.add_argument("--ciia", default="paper",
                        help="a named profile's accelerated share: paper | bench:PATH | a "
                        "share in (0, 1] (default paper)")  # fmt: skip
    parser.add_argument("--servers", type=int, default=1, help="edge servers (default 1)")
    parser.add_argument("--seconds", type=float, default=60.0, help="per run, s (default 60)")
    parser.add_argument("--ramp", default="",
                        help="device counts to run each system at, e.g. 1,2,4,8,16 (default "
                        "none)")  # fmt: skip
    parser.add_argument("--order", choices=FIELD_ORDERS, default=server.order,
                        help="which queued request the server runs next; evaluation orders "
                        "no server runs: 'oracle', the device whose shown masks score lowest "
                        "against the ground truth; 'new-content' and 'new-content-age', the "
                        "device whose own new-content share (plus 0.5 x its masks' age in s) "
                        f"is highest (default {server.order})")  # fmt: skip
    parser.add_argument("--max-batch", default="auto",
                        help="the servers' batch limit, or 'auto': the size up to "
                        f"{server.max_batch} with the best throughput in the edge's cost "
                        "model (default auto)")  # fmt: skip
    add_system_arguments(parser)
    pacing = ClientConfig().pacing
    parser.add_argument("--pacing", type=float, default=pacing,
                        help="devices pace their sends so that requests wait about this "
                        "many model calls in the server's queue (edgeis-client's pacing; "
                        f"default {pacing:g}, 0: off)")  # fmt: skip
    add_device_ms_argument(parser)
    parser.add_argument(
        "--lte-traces",
        type=Path,
        help="folder of mahimahi NAME.up/NAME.down pairs for the LTE devices",
    )
    parser.add_argument("--alone", action="store_true",
                        help="also run each device of the main run alone on the edge, the same "
                        "scene and link (each device row's alone_mean_iou: what sharing the "
                        "edge costs it)")  # fmt: skip
    parser.add_argument("--record", type=Path,
                        help="write each device's request stream of the main run into this "
                        "folder (for edgeis loadtest --replay)")  # fmt: skip
    add_segmenter_arguments(parser)
    parser.add_argument("--json", type=Path, required=True, help="write the results here")
    parser.add_argument("--plots", type=Path, help="draw the figures into this folder")


def _max_batch(text: str, edge: EdgeCostModel) -> int:
    if text == "auto":
        return edge.best_batch(EdgeSpec.max_batch)
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"--max-batch {text!r}: a count or 'auto'") from None
    if value < 1:
        raise ValueError(f"--max-batch {text!r}: must be >= 1")
    return value


def _counts(text: str) -> list[int]:
    if not text:
        return []
    try:
        counts = sorted({int(x) for x in text.split(",")})
    except ValueError:
        raise ValueError(f"--ramp {text!r}: expected device counts, e.g. 1,2,4,8") from None
    if counts[0] < 1:
        raise ValueError(f"--ramp {text!r}: counts must be >= 1")
    return counts


def field_command(args: argparse.Namespace) -> int:
    try:
        if args.devices < 1 or args.servers < 1 or args.seconds <= 0:
            raise ValueError("--devices and --servers must be >= 1 and --seconds > 0")
        if args.first_seed < 0:
            raise ValueError(f"--first-seed {args.first_seed}: must be >= 0")
        mix = parse_mix(args.mix)
        systems = systems_from_args(resolve_systems(args.systems), args)
        edge = resolve_cost_model(args.edge_profile, ciia=args.ciia)
        timing = device_timing(args.device_ms)
        ramp = _counts(args.ramp)
        server = EdgeSpec(max_batch=_max_batch(args.max_batch, edge), order=args.order)
        if args.pacing < 0:
            raise ValueError(f"--pacing {args.pacing}: must be >= 0")
        if args.lte_traces is not None and not args.lte_traces.is_dir():
            raise ValueError(f"--lte-traces {args.lte_traces}: not a folder")
        model = edge_model_from_args(args)
        document = run_document(
            systems=systems, mix=mix, args=args, edge=edge, timing=timing, ramp=ramp,
            server=server, model=model,
        )  # fmt: skip
    except ValueError as error:
        print(f"edgeis field: {error}", file=sys.stderr)
        return 2
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(document, indent=1) + "\n")
    for system in document["systems"]:
        print(f"{system['name']:>10}  {args.devices} devices  IoU {system['mean_iou']:.3f}  "
              f"(1 device {document['single_device'][system['name']]:.3f})  "
              f"fairness results {system['fairness_results']:.3f} IoU {system['fairness_iou']:.3f}"
              f"  age p50 {system['mask_age_ms_p50']:.0f} ms")  # fmt: skip
    if args.plots is not None:
        from edgeis.evaluation.field.plots import draw_field

        for path in draw_field(document, args.plots):
            print(f"wrote {path}")
    return 0


def run_document(
    *,
    systems: Sequence[SystemSpec],
    mix: tuple[MixEntry, ...],
    args: argparse.Namespace,
    edge: EdgeCostModel,
    timing: DeviceTiming,
    ramp: Sequence[int],
    server: EdgeSpec,
    model: EdgeModel | None = None,
) -> dict[str, object]:
    """Every run the flags ask for, as the JSON document (see the module docstring)."""

    def config(
        system: SystemSpec,
        count: int,
        servers: int,
        record: Path | None = None,
        only: int | None = None,
    ) -> FieldConfig:
        devices = device_specs(count, mix, args.dataset, args.lte_traces, args.seconds,
                               args.first_seed)  # fmt: skip
        return FieldConfig(
            system=system, devices=devices if only is None else (devices[only],),
            edge=edge, seconds=args.seconds, servers=servers, server=server, timing=timing,
            record_dir=record, pacing=args.pacing, model=model,
        )  # fmt: skip

    counts = sorted({1, *ramp} - {args.devices})
    progress = Progress(len(systems) * (1 + len(counts) + (args.devices if args.alone else 0)))
    rows, servers, single, ramp_rows = [], [], {}, []
    for system in systems:
        progress.start(f"{system.name} x {args.devices}")
        record = None if args.record is None else args.record / system.name
        summary, server_rows = run_field(config(system, args.devices, args.servers, record))
        progress.done(f"IoU {summary['mean_iou']}")
        rows.append(summary)
        servers += server_rows
        if args.alone:
            for index, device in enumerate(summary["devices"]):  # type: ignore[arg-type]
                progress.start(f"{system.name}: {device['name']} alone")
                by_itself, _ = run_field(config(system, args.devices, 1, only=index))
                device["alone_mean_iou"] = by_itself["mean_iou"]
                progress.done(f"IoU {by_itself['mean_iou']}")
        by_count = {args.devices: summary}
        for count in counts:
            progress.start(f"{system.name} x {count}")
            by_count[count], _ = run_field(config(system, count, args.servers))
            progress.done(f"IoU {by_count[count]['mean_iou']}")
        single[system.name] = by_count[1]["mean_iou"]
        for count in sorted(by_count):
            if count == 1 or count in ramp or count == args.devices:
                run = by_count[count]
                ramp_rows.append({
                    "system": system.name, "devices": count, "mean_iou": run["mean_iou"],
                    "mask_age_ms_p50": run["mask_age_ms_p50"],
                    "results_per_s": run["results_per_s"],
                    "fairness_results": run["fairness_results"],
                })  # fmt: skip
    knees = {}
    for system in systems:
        points = {r["devices"]: r["mean_iou"] for r in ramp_rows
                  if r["system"] == system.name and r["devices"] in ramp}  # fmt: skip
        knees[system.name] = knee(points, single[system.name]) if points else None
    return {
        "systems": rows, "single_device": single, "servers": servers, "ramp": ramp_rows,
        "knee": knees,
        "config": {
            "devices": args.devices, "mix": args.mix, "dataset": args.dataset,
            "first_seed": args.first_seed,
            "seconds": args.seconds, "servers": args.servers, "edge": edge.to_dict(),
            "server": dataclasses.asdict(server),
            "device_timing": "measured" if timing.measured else dataclasses.asdict(timing),
            "pacing": args.pacing, "order": args.order, "send_size": args.send_size,
            "tile_qualities": ",".join(
                sorted({t for s in systems if (t := s.tile_qualities_text()) is not None})
            ) or None,
            "segmenter": "oracle" if model is None else model.describe(),
            "lte_traces": None if args.lte_traces is None else str(args.lte_traces),
        },
    }  # fmt: skip
