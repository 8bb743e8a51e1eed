"""How much the acceleration has to shorten the model's time for the default system to gain a
given mean IoU over the old default, by simulation.

The default system's edge runs the contour-instructed model (paper IV), the old default the stock
one; in the simulation the accelerated model's time is the edge profile's times its share
(``--ciia``). This runs the old default once per network and each accelerated system at each
share of ``--factors`` (the same scenes, links and fixed device costs, so only the model's time
changes), and reports each point's gain in mean IoU and its bytes up against the old default.
The share a gain needs is read off the points: the largest share whose gain reaches it,
interpolated linearly between the two points that bracket it (None when no point reaches it;
the largest share measured when the first does). A share measured by ``edgeis bench edge`` can
be marked beside them (``--mark bench:PATH``).

    python -m edgeis.evaluation.ciia_sweep [--networks lte,wifi-2.4ghz,wifi-5ghz]
        [--factors 1,0.9,0.85,0.8,0.7,0.52] [--systems edgeis,edgeis-best-effort]
        [--edge-profile agx-xavier] [--seconds 10] [--seeds 2] [--device-ms 15,9,5]
        [--gain 0.02] [--mark bench:PATH] --json F
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from edgeis.evaluation.edge_profiles import resolve_edge_profile, with_ciia
from edgeis.evaluation.flags import add_device_ms_argument, device_timing
from edgeis.evaluation.progress import Progress
from edgeis.evaluation.runs import EvalConfig, run_one, system_row
from edgeis.evaluation.systems import SYSTEMS, SystemSpec, resolve_systems
from edgeis.netem import resolve_profile
from edgeis.provenance import provenance

PROGRAM = "python -m edgeis.evaluation.ciia_sweep"
REFERENCE = "edgeis-old-default"
DEFAULT_FACTORS = "1,0.9,0.85,0.8,0.7,0.52"


def share_for_gain(points: Sequence[tuple[float, float]], gain: float) -> float | None:
    """The largest model-time share whose gain reaches ``gain``, from (share, gain) ``points``:
    interpolated linearly between the two shares that bracket the crossing, going from the
    largest share down; the largest share when it already reaches it; None when none does."""
    ordered = sorted(points, reverse=True)
    if not ordered:
        return None
    if ordered[0][1] >= gain:
        return ordered[0][0]
    for (high, high_gain), (low, low_gain) in itertools.pairwise(ordered):
        if low_gain >= gain:
            return high + (gain - high_gain) * (low - high) / (low_gain - high_gain)
    return None


def parse_factors(text: str) -> list[float]:
    """``--factors``: distinct shares in (0, 1], largest first; ValueError otherwise."""
    try:
        factors = sorted({float(x) for x in text.split(",") if x.strip()}, reverse=True)
    except ValueError:
        raise ValueError(f"--factors {text!r}: expected shares, e.g. 1,0.9,0.8") from None
    if not factors or not all(0.0 < f <= 1.0 for f in factors):
        raise ValueError(f"--factors {text!r}: each share must be in (0, 1]")
    return factors


def _run(config: EvalConfig, system: SystemSpec, workdir: Path) -> dict[str, object]:
    reports = [run_one(config, system, seed, workdir) for seed in range(len(config.sources()))]
    return system_row(system.name, reports)


def sweep(
    *,
    networks: Sequence[str],
    factors: Sequence[float],
    systems: Sequence[SystemSpec],
    base: EvalConfig,
    gain: float,
    progress: Progress,
) -> list[dict[str, object]]:
    """One entry per network: the old default's row and each system's points (see the module
    docstring). ``base``: the evaluation every run shares, but for its network and systems."""
    out = []
    with tempfile.TemporaryDirectory(prefix="edgeis-ciia-sweep-") as workdir:
        for network in networks:
            progress.start(f"{network}: {REFERENCE}")  # the stock model: no share applies
            reference = _run(replace(base, network=network), SYSTEMS[REFERENCE], Path(workdir))
            progress.done(f"IoU {reference['mean_iou']:.3f}")
            entry: dict[str, object] = {
                "network": network,
                "reference": {k: reference[k] for k in ("mean_iou", "bytes_up", "rtt_ms_p50")},
                "systems": [],
            }
            for system in systems:
                points = []
                for factor in factors:
                    progress.start(f"{network}: {system.name} at {factor:g}")
                    row = _run(_with(base, network=network, factor=factor), system, Path(workdir))
                    points.append({
                        "factor": factor, "mean_iou": row["mean_iou"],
                        "gain": row["mean_iou"] - reference["mean_iou"],  # type: ignore[operator]
                        "bytes_up": row["bytes_up"],
                        "bytes_ratio": row["bytes_up"] / reference["bytes_up"],  # type: ignore[operator]
                        "rtt_ms_p50": row["rtt_ms_p50"],
                    })  # fmt: skip
                    progress.done(f"gain {points[-1]['gain']:+.3f}")
                needed = share_for_gain([(p["factor"], p["gain"]) for p in points], gain)
                entry["systems"].append(  # type: ignore[attr-defined]
                    {"name": system.name, "points": points, "share_for_gain": needed}
                )
            out.append(entry)
    return out


def _with(base: EvalConfig, *, network: str, factor: float) -> EvalConfig:
    return replace(base, network=network, edge=with_ciia(base.edge, f"{factor!r}"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.splitlines()[0])
    parser.add_argument("--networks", default="lte,wifi-2.4ghz,wifi-5ghz")
    parser.add_argument(
        "--factors",
        default=DEFAULT_FACTORS,
        help=f"accelerated shares of the model time (default {DEFAULT_FACTORS})",
    )
    parser.add_argument(
        "--systems",
        default="edgeis,edgeis-best-effort",
        help="the accelerated systems (default edgeis,edgeis-best-effort)",
    )
    parser.add_argument("--dataset", default="synthetic:medium")
    parser.add_argument("--edge-profile", default="agx-xavier")
    parser.add_argument("--seconds", type=float, default=10.0, help="per run (s)")
    parser.add_argument("--seeds", type=int, default=2, help="synthetic scenes per point")
    add_device_ms_argument(parser, default="15,9,5")
    parser.add_argument(
        "--gain",
        type=float,
        default=0.02,
        help="the gain in mean IoU whose share is read off (default 0.02)",
    )
    parser.add_argument("--mark", help="bench:PATH, a measured share to show beside the points")
    parser.add_argument("--json", type=Path, required=True, help="write the sweep here")
    args = parser.parse_args(argv)
    interpreter, *module = PROGRAM.split()
    started = provenance([*module, *(sys.argv[1:] if argv is None else argv)], program=interpreter)
    try:
        factors = parse_factors(args.factors)
        networks = [n.strip() for n in args.networks.split(",") if n.strip()]
        if not networks:
            raise ValueError(f"--networks {args.networks!r}: name at least one")
        for network in networks:
            resolve_profile(network)  # ValueError naming it when unknown
        systems = resolve_systems(args.systems)
        plain = [s.name for s in systems if not s.accelerated]
        if plain:
            raise ValueError(f"--systems: {', '.join(plain)} run the stock model; no share moves "
                             "their time")  # fmt: skip
        if args.seconds <= 0 or args.seeds < 1:
            raise ValueError("--seconds must be > 0 and --seeds >= 1")
        edge = resolve_edge_profile(args.edge_profile)
        mark = None if args.mark is None else with_ciia(edge, args.mark).ciia_factor
        base = EvalConfig(
            systems=tuple(systems), dataset=args.dataset, network=networks[0], mode="sim",
            motion="medium", edge=edge, seconds=args.seconds, seeds=args.seeds,
            timing=device_timing(args.device_ms),
        )  # fmt: skip
        base.sources()  # a dataset it cannot open fails before the runs
    except ValueError as error:
        print(f"{PROGRAM}: {error}", file=sys.stderr)
        return 2
    progress = Progress(len(networks) * (1 + len(systems) * len(factors)))
    rows = sweep(networks=networks, factors=factors, systems=systems, base=base,
                 gain=args.gain, progress=progress)  # fmt: skip
    for entry in rows:
        for system in entry["systems"]:  # type: ignore[attr-defined]
            needed = system["share_for_gain"]
            shown = "none measured" if needed is None else f"{needed:.3f}"
            print(f"{entry['network']:>12} {system['name']:>18}: +{args.gain:g} mean IoU needs "
                  f"the model at {shown} x its time")  # fmt: skip
    config = {
        "dataset": args.dataset, "edge_profile": edge.name, "edge_model_ms": edge.model_ms,
        "seconds": args.seconds, "seeds": args.seeds,
        "device_timing": base.to_dict()["device_timing"], "gain": args.gain,
        "reference": REFERENCE, "measured_share": mark, "measured_share_source": args.mark,
    }  # fmt: skip
    document = {"sweep": rows, "config": config, "provenance": started}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(document, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
