"""``edgeis report``: ``docs/results.md`` from the JSON files the benchmarks and evaluations
write, so that no figure is copied by hand.

    edgeis report            # docs/results/*.json -> docs/results.md and README.md's table
    edgeis report --check    # exit 1 when either is not what the JSON gives

Each JSON file becomes one section: what it measures, the command that produced it, the CPU
model, the cores and the date (its ``provenance``, ``edgeis.provenance``), and its tables.
Sections come in the order of ``SECTIONS``, files of one kind in name order; a file this
module does not know is refused, not skipped.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from edgeis.netem.profiles import TRACE_PREFIX
from edgeis.provenance import KEY as PROVENANCE

Document = Mapping[str, Any]
RESULTS_DIR = Path("docs/results")
OUT = Path("docs/results.md")
README = Path("README.md")


class ReportError(ValueError):
    """A results file that cannot be reported (the message names the file and why)."""


def _number(value: Any, digits: int) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, int) and not isinstance(value, bool) and digits == 0:
        return f"{value:,}"
    return f"{float(value):,.{digits}f}"


def _signed(value: float, digits: int) -> str:
    """``value`` with its sign, rounded (a value that rounds to zero reads +0.000, not -0.000)."""
    return f"{round(value, digits) + 0.0:+.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _mean(values: Sequence[float]) -> float:
    kept = [v for v in values if v is not None and not math.isnan(v)]
    return sum(kept) / len(kept) if kept else math.nan


def _median(values: Sequence[float]) -> float:
    kept = sorted(v for v in values if v is not None and not math.isnan(v))
    if not kept:
        return math.nan
    middle = len(kept) // 2
    return kept[middle] if len(kept) % 2 else (kept[middle - 1] + kept[middle]) / 2


Column = tuple[str, str, int | None]
"""(header, key, digits): digits None shows the value as text."""


def _columns_table(columns: Sequence[Column], records: Sequence[Mapping[str, Any]]) -> str:
    """A table of ``records`` (one row each), one column per ``(header, key, digits)``;
    KeyError for a record without a key (a null value shows as "-")."""
    rows = [
        [str(r[key]) if digits is None else _number(r[key], digits)
         for _, key, digits in columns]
        for r in records
    ]  # fmt: skip
    return _table([header for header, _, _ in columns], rows)


MODEL_COLUMNS: tuple[Column, ...] = (
    ("weights", "weights", None), ("scenes", "scenes", 0), ("frames", "frames", 0),
    ("objects", "objects", 0), ("mean IoU", "mean_iou", 3), ("false@0.5", "false_rate_50", 3),
    ("false@0.75", "false_rate_75", 3), ("false positives", "false_positives", 0),
)  # fmt: skip
DEMO_COLUMNS: tuple[Column, ...] = (
    ("device", "client_id", None), ("frames", "frames", 0), ("fps", "fps", 1),
    ("offloads answered", "offloads_answered", 0), ("rtt ms p50", "rtt_ms_p50", 1),
    ("mask age ms p50", "mask_age_ms_p50", 0), ("mean IoU", "mean_iou", 3),
    ("IoU from first mask", "mean_iou_after_first_mask", 3),
    ("false@0.75", "false_rate_075", 3),
)  # fmt: skip
EVAL_COLUMNS: tuple[Column, ...] = (
    ("system", "name", None), ("mean IoU", "mean_iou", 3), ("false@0.5", "false_rate_05", 3),
    ("false@0.75", "false_rate_075", 3), ("device ms p50", "device_ms_p50", 1),
    ("mask age ms p50", "mask_age_ms_p50", 0),
)  # fmt: skip


def _setting(value: Any) -> str:
    """A run setting as the page shows it: floats to four significant digits."""
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _run_note(config: Mapping[str, Any], keys: Sequence[str] | None = None) -> str:
    shown = [k for k in (keys if keys is not None else config) if k in config]
    parts = [f"{k} {_setting(config[k])}" for k in shown]
    timing = config.get("device_timing")
    if isinstance(timing, Mapping) and timing.get("measured") is False:
        steps = ", ".join(
            f"{k.removesuffix('_ms')} {v:g}" for k, v in timing.items() if k != "measured"
        )
        parts.append(f"device steps fixed at {steps} ms")
    return f"Run: {', '.join(parts)}.\n\n" if parts else ""


def model_section(doc: Document) -> str:
    """``python -m edgeis.training.evaluate``: the model's held-out scores."""
    return _columns_table(MODEL_COLUMNS, [doc])


def demo_section(doc: Document) -> str:
    """``edgeis demo``: one row per device."""
    return _run_note(doc.get("config", {})) + _columns_table(DEMO_COLUMNS, doc["clients"])


def _dataset_name(sequence: str) -> str:
    """The dataset of a transfer-eval sequence ref: its kind, and for a synthetic scene its
    preset (``synthetic:medium``), so that results on different presets read apart."""
    kind, _, rest = sequence.partition(":")
    return f"{kind}:{rest.split(':', 1)[0]}" if kind == "synthetic" else kind


def transfer_section(doc: Document) -> str:
    """``edgeis transfer-eval``: mean IoU per sequence and tracker, and the mean over
    sequences with the per-frame time."""
    rows = [r for r in doc["results"] if "tracker" in r and "mean_iou" in r]
    if not rows:
        raise ReportError("no tracker results")
    trackers = list(dict.fromkeys(r["tracker"] for r in rows))
    sequences = list(dict.fromkeys(r["sequence"] for r in rows))
    by = {(r["sequence"], r["tracker"]): r for r in rows}
    matrix = [
        [f"`{s}`", *(_number(by[(s, t)]["mean_iou"], 3) if (s, t) in by else "-" for t in trackers)]
        for s in sequences
    ]
    summary = []
    for t in trackers:
        mine = [r for r in rows if r["tracker"] == t]
        times = [ms for r in mine for ms in r.get("per_frame_ms", [])]
        summary.append([
            t, _number(_mean([r["mean_iou"] for r in mine]), 3),
            _number(_mean([r["false_rate_075"] for r in mine]), 3), _number(_median(times), 1),
        ])  # fmt: skip
    interval = rows[0].get("interval")
    intro = f"An edge result every {interval} frames.\n\n" if interval else ""
    return (
        intro
        + _table(("sequence", *trackers), matrix)
        + "\n\nMean over the sequences (ms: median per-frame time of the tracker, every frame):"
        + "\n\n"
        + _table(("tracker", "mean IoU", "false@0.75", "ms per frame p50"), summary)
    )


def eval_section(doc: Document) -> str:
    """``edgeis eval``: one row per system."""
    keys = ("mode", "dataset", "network", "motion", "edge_profile", "edge_model_ms", "ciia_factor",
            "seconds", "seeds", "segmenter", "send_size", "tile_qualities")  # fmt: skip
    return _run_note(doc.get("config", {}), keys) + _columns_table(EVAL_COLUMNS, doc["systems"])


def bench_edge_section(doc: Document) -> str:
    """``edgeis bench edge``: the model's stage times by variant, and batching."""
    variants = doc["variants"]
    base = variants[0]
    rows = [
        [
            v["name"],
            _number(v["rpn_ms"], 1),
            _number(v["heads_ms"], 1),
            _number(v["total_ms"], 1),
            _number(v["total_ms"] / base["total_ms"], 2),
            _number(v.get("iou_vs_vanilla"), 3),
        ]
        for v in variants
    ]
    single = doc["batching"][0]["frames_per_s"]
    batching = [
        [str(b["batch"]), _number(b["frames_per_s"], 2), _number(b["frames_per_s"] / single, 2)]
        for b in doc["batching"]
    ]
    intro = f"{doc.get('frames')} frames of `{doc.get('source')}`; {doc.get('device')}.\n\n"
    return (
        intro
        + _table(
            (
                "variant",
                "RPN ms",
                "heads ms",
                "total ms",
                f"total / {base['name']}",
                "mask IoU vs vanilla",
            ),
            rows,
        )
        + "\n\n"
        + _table(("batch", "frames/s", "x batch 1"), batching)
    )


def _found(share: float, appeared: int) -> str:
    return f"{round(share * appeared)} of {appeared}" if appeared else "none appeared"


def accel_eval_section(doc: Document) -> str:
    """``edgeis accel-eval``: per sequence and in total, the accelerated model against the
    stock one on the same requests."""
    rows = [
        [
            f"`{r['sequence']}`" if r["sequence"] != "all" else "all",
            r["name"],
            str(r["requests"]),
            _number(r["model_time_ratio"], 3),
            _number(r["agreement"], 4),
            _number(r["agreement_regions_only"], 4),
            _found(r["found_within_two"], r["appeared"]),
            _found(r["reference_found_within_two"], r["appeared"]),
            ", ".join(f"{k} {v}" for k, v in r["full_search"].items() if v) or "none",
        ]
        for r in [*doc["runs"], *doc["totals"]]
    ]
    precision = {True: "the backbone in bfloat16", False: "float32"}.get(doc.get("backbone_bf16"))
    served = f", {precision}" if precision else ""
    intro = (
        f"The device sends every {doc['interval']}-th frame; {doc['threads']} torch "
        f"thread(s){served}. Model time and agreement are against the stock model run on the "
        "same requests.\n\n"
    )
    return intro + _table(
        ("sequence", "run", "requests", "model time / stock", "agreement",
         "agreement, regions only", "objects found within two results",
         "stock on the same requests", "full searches"),
        rows,
    )  # fmt: skip


def demo_ab_section(doc: Document) -> str:
    """``python -m edgeis.bench.demo_ab``: live demo runs with the accelerated and the stock
    model, alternating, and their medians."""
    rows = [
        [str(r["run"]), r["variant"], _number(r["mean_iou"], 3), _number(r["model_ms_p50"], 1),
         str(r["offloads_answered"])]
        for r in doc["demo_runs"]
    ]  # fmt: skip
    summary = doc["summary"]
    medians = [
        [name, str(summary[name]["runs"]), _number(summary[name]["mean_iou"], 3),
         _number(summary[name]["model_ms_p50"], 1)]
        for name in ("accelerated", "stock")
    ]  # fmt: skip
    config = doc["config"]
    intro = (
        f"{config['pairs']} pairs of `edgeis demo --clients {config['clients']} --seconds "
        f"{config['seconds']:g}` runs, `--accelerate` and `--no-accelerate` alternating. Model "
        f"time, accelerated over stock, the median of the pairs' ratios: "
        f"{_number(summary['model_time_ratio'], 3)} (pairs: "
        f"{', '.join(_number(r, 3) for r in summary['pair_ratios'])}).\n\n"
    )
    header = ("variant", "runs", "mean IoU (median of runs)", "model ms p50 (median)")
    return (
        intro
        + _table(header, medians)
        + "\n\n"
        + _table(("pair", "variant", "mean IoU", "model ms p50", "offloads answered"), rows)
    )


def calibration_section(doc: Document) -> str:
    """``python -m edgeis.bench.calibration``: the server's batch-limit rule against a short
    unpaired one, on windows of the same rounds."""
    server, reference = doc["server_rule"], doc["reference_rule"]
    rows = [
        [size, _number(fps, 2), _number(doc["against_single"][size], 3),
         str(server["picked"][size]), str(reference["picked"][size])]
        for size, fps in doc["frames_per_s"].items()
    ]  # fmt: skip
    intro = (
        f"{len(doc['rounds']['1'])} rounds, batch sizes interleaved in each; a size's fastest "
        f"round serves {doc['median_spread']:.2f} x the frames of its slowest (median over "
        "sizes). The server's rule "
        f"(each size against single calls in the same round, the smallest within the margin of "
        f"the best) decides each window of {server['window_rounds']} rounds; the reference (the "
        f"most frames/s of the median round) each window of {reference['window_rounds']}. Over "
        f"all rounds the server's rule picks batch {doc['chosen_over_all_rounds']}.\n\n"
    )
    return intro + _table(
        ("batch", "frames/s p50", "x single calls, same rounds",
         f"picked by the server's rule ({server['window_rounds']} rounds)",
         f"picked by the reference ({reference['window_rounds']} rounds)"),
        rows,
    )  # fmt: skip


def ciia_sweep_section(doc: Document) -> str:
    """``python -m edgeis.evaluation.ciia_sweep``: each accelerated system's gain over the old
    default as the model's time shrinks, and the share a gain needs."""
    config = doc["config"]
    factors = sorted({p["factor"] for e in doc["sweep"] for s in e["systems"] for p in s["points"]},
                     reverse=True)  # fmt: skip
    rows = []
    for entry in doc["sweep"]:
        for system in entry["systems"]:
            by_factor = {p["factor"]: p for p in system["points"]}
            cells = [
                f"{_signed(p['gain'], 3)} at {p['bytes_ratio']:.2f} x"
                if (p := by_factor.get(f))
                else "-"
                for f in factors
            ]
            rows.append([_network_name(entry["network"]), system["name"],
                         _number(entry["reference"]["mean_iou"], 3), *cells,
                         _number(system["share_for_gain"], 3)])  # fmt: skip
    mark = config.get("measured_share")
    measured = (f" The share measured by `{config['measured_share_source']}`: "
                f"{_number(mark, 3)}." if mark is not None else "")  # fmt: skip
    intro = (
        f"`{config['dataset']}`, {config['seconds']:g} s x {config['seeds']} seeds a point, edge "
        f"`{config['edge_profile']}` ({_number(config['edge_model_ms'], 0)} ms a frame, the "
        f"accelerated systems' times that x the share); device costs "
        f"{_device_costs(config['device_timing'])}. Each cell: the system's mean IoU less the "
        f"old default's (`{config['reference']}`, the stock model), at its bytes up over the old "
        f"default's; the last column, the share at which the gain reaches "
        f"{config['gain']:g} (interpolated; - where none measured does).{measured}\n\n"
    )
    header = ("network", "system", "old default IoU", *(f"share {f:g}" for f in factors),
              f"share for +{config['gain']:g}")  # fmt: skip
    return intro + _table(header, rows)


def vo_section(doc: Document) -> str:
    """``python -m edgeis.bench.vo``: the tracker's per-frame time against one full-frame
    DIS-medium call timed beside it, per source and over all their frames."""
    per_source = [(r["source"], r["summary"]) for r in doc.get("sources", [])]
    label = "all frames" if per_source else doc["source"]
    rows = [
        [
            f"`{name}`" if name != "all frames" else name,
            _number(m["predict_median_ms"], 1), _number(m["predict_p95_ms"], 1),
            _number(m["dis_medium_median_ms"], 1), _number(m["median_ratio"], 2),
            _number(m["p95_ratio"], 2), _number(m["cpu_median_ratio"], 2),
            _number(m["cpu_p95_ratio"], 2),
        ]
        for name, m in [*per_source, (label, doc["summary"])]
    ]  # fmt: skip
    intro = (
        f"One core (core {doc['core']}); after each frame's `predict` the same core runs one "
        "full-frame DIS-medium flow, and the tracker's time is given as a ratio to its median "
        f"(budget: median {doc['budget']['median_ratio']:g} x, p95 "
        f"{doc['budget']['p95_ratio']:g} x).\n\n"
    )
    return intro + _table(
        ("source", "predict p50 ms", "p95 ms", "DIS-medium p50 ms", "p50 / DIS", "p95 / DIS",
         "p50 / DIS, CPU time", "p95 / DIS, CPU time"),
        rows,
    )  # fmt: skip


SENT = {
    "model": ", frames at the model's input size",
    "captured": ", frames as captured",
    "auto": ", frames at the model's input size while the uplink holds results back",
}
"""How a run's ``send_size`` reads in its note (``edgeis.client.config.SEND_SIZES``)."""


def _sending(config: Mapping[str, Any]) -> str:
    """ ", frames at the model's input size" (``SENT``) where a field run set every
    system's send size, and ", tiles at qualities H/M/L" where it set their tile qualities; ""
    where each system sent as it does."""
    size = config.get("send_size")
    qualities = config.get("tile_qualities")
    tiles = "" if qualities is None else f", tiles at qualities {qualities}"
    if size is None:
        return tiles
    return SENT[size] + tiles


def _network_name(network: str | None) -> str | None:
    """A run's network as a row names it: a recorded link by its trace files' names
    ("trace:ATT-LTE-driving.up,ATT-LTE-driving.down"), a profile as it is."""
    if network is None or not network.startswith(TRACE_PREFIX):
        return network
    paths = network[len(TRACE_PREFIX) :].split(",")
    return TRACE_PREFIX + ",".join(Path(part).name for part in paths)


def _segmenter(config: Mapping[str, Any]) -> str:
    """ ", the edge running maskrcnn:..." where the edge ran a model on the frames; "" where
    the oracle answered."""
    segmenter = config.get("segmenter", "oracle")
    return "" if segmenter == "oracle" else f", the edge running `{segmenter}` on the frames"


def _device_costs(timing: object) -> str:
    if isinstance(timing, Mapping):
        return (f"fixed, {timing['process_ms']:g} / {timing['prepare_ms']:g} / "
                f"{timing['accept_ms']:g} ms to process / encode / accept")  # fmt: skip
    return "the CPU time measured"


DEVICE_HEADER = ("system", "device", "link", "mean IoU", "alone", "results/s", "mask age p50 ms",
                 "queue wait ms")  # fmt: skip


def _first_seed(config: Mapping[str, Any]) -> str:
    """The scene seeds of a field run whose devices do not start at seed 0."""
    first = config.get("first_seed", 0)
    return f" seeds {first}-{first + config['devices'] - 1}" if first else ""


def field_section(doc: Document) -> str:
    """``edgeis field``: each system on the shared edge, against its one-device figure."""
    config = doc["config"]
    single = doc["single_device"]
    rows = [
        [
            s["name"],
            _number(s["mean_iou"], 3),
            _number(single.get(s["name"]), 3),
            _number(s["mean_iou"] / single[s["name"]], 2) if single.get(s["name"]) else "-",
            _number(s["mask_age_ms_p50"], 0),
            _number(s["results_per_s"], 1),
            _number(s["fairness_results"], 3),
            _number(s["min_iou_share"], 2),
            _number(s.get("order_gain_bound"), 3),
            _number(s["bytes_up"] / 1e6, 1),
        ]
        for s in doc["systems"]
    ]
    devices = [
        [s["name"], d["name"], d.get("link", d["network"]), _number(d["mean_iou"], 3),
         _number(d.get("alone_mean_iou"), 3), _number(d["results_per_s"], 2),
         _number(d["mask_age_ms_p50"], 0), _number(d.get("queue_wait_ms_mean"), 0)]
        for s in doc["systems"]
        for d in s["devices"]
    ]  # fmt: skip
    servers = [
        [r["system"], r["server_id"], _number(r["utilisation"], 2),
         _number(r["queue_depth_p95"], 1),
         ", ".join(f"{k}: {v}" for k, v in r["batch_sizes"].items()), str(r["refusals"])]
        for r in doc["servers"]
    ]  # fmt: skip
    edge = config["edge"]
    intro = (
        f"{config['devices']} devices ({config['mix']}) on `{config['dataset']}`"
        f"{_first_seed(config)}, "
        f"{config['seconds']:g} s, {config['servers']} server(s) `{edge['name']}` "
        f"({_number(edge['frame_ms'], 0)} ms a frame, CIIA x {_number(edge['ciia_factor'], 2)}), "
        f"batch limit {config['server']['max_batch']}, order {config['server']['order']}, "
        f"pacing {config.get('pacing', 0)}{_sending(config)}{_segmenter(config)}; device costs "
        f"{_device_costs(config['device_timing'])}."
        " A server's utilisation is its model's busy share of the run (a call still running at "
        "the end counts whole). Any order's gain: what any serving order could add to the mean "
        "IoU, estimated from the run's queue waits and each device's IoU per second of mask age "
        "(`edgeis.evaluation.field.headroom`; - where the file predates it).\n\n"
    )
    return (
        intro
        + _table(
            (
                "system",
                "mean IoU",
                "1 device",
                "shared / alone",
                "mask age p50 ms",
                "results/s",
                "fairness (results)",
                "lowest device / mean",
                "any order's gain, upper estimate",
                "MB up",
            ),
            rows,
        )
        + "\n\n"
        + _table(
            ("system", "server", "utilisation", "queue p95", "batch sizes", "refusals"), servers
        )
        + "\n\nPer device (alone: the same device, scene and link with the edge to itself, "
        "`--alone`; queue wait: the mean of its answered requests'):\n\n"
        + _table(DEVICE_HEADER, devices)
    )


def replay_section(doc: Document) -> str:
    """``edgeis loadtest --replay``: recorded streams against real servers, stage by stage."""
    rows = [
        [str(s["clients"]), _number(s["offered_per_s"], 1), _number(s["answered_per_s"], 1),
         ", ".join(f"{k} {v}" for k, v in s["status_counts"].items()),
         _number(s["latency_ms_p50"], 1), _number(s["latency_ms_p95"], 1),
         _number(s["latency_ms_p99"], 1), _number(s["fairness_answered"], 3)]
        for s in doc["stages"]
    ]  # fmt: skip
    knee = doc.get("knee")
    note = (f"The knee (p95 latency twice the first stage's): {knee['clients']} devices, "
            f"{_number(knee['offered_per_s'], 1)} requests/s." if knee
            else "No stage doubled the first stage's p95 latency.")  # fmt: skip
    return (
        _table(
            (
                "devices",
                "offered /s",
                "answered /s",
                "statuses",
                "p50 ms",
                "p95 ms",
                "p99 ms",
                "fairness",
            ),
            rows,
        )
        + f"\n\n{note}"
    )


SECTIONS: tuple[tuple[str, str, Callable[[Document], bool], Callable[[Document], str]], ...] = (
    (
        "Bundled model, held-out scenes",
        "mean IoU and false rates of the served model on scenes it was not trained on",
        lambda d: "objects" in d and "weights" in d,
        model_section,
    ),
    (
        "Demo",
        "an edge server and two devices on loopback over real zenoh",
        lambda d: "clients" in d,
        demo_section,
    ),
    (
        "Mask transfer",
        "how well each tracker carries the edge's masks between results",
        lambda d: "results" in d,
        transfer_section,
    ),
    (
        "Field deployment",
        "devices sharing edge servers on a virtual clock (edgeis field)",
        lambda d: "single_device" in d and "systems" in d,
        field_section,
    ),
    (
        "Replayed load",
        "recorded device request streams against a real edgeis-server (loadtest --replay)",
        lambda d: "stages" in d and "knee" in d,
        replay_section,
    ),
    (
        "System evaluation",
        "the paper's experiments (systems on one network)",
        lambda d: "systems" in d,
        eval_section,
    ),
    (
        "Acceleration on full sequences",
        "contour-instructed inference with the device's own priors against the stock model "
        "(edgeis accel-eval)",
        lambda d: "runs" in d and "totals" in d,
        accel_eval_section,
    ),
    (
        "Device per-frame cost",
        "the edgeis tracker's time a frame against one full-frame dense flow "
        "(python -m edgeis.bench.vo)",
        lambda d: "dis_medium" in d and "summary" in d,
        vo_section,
    ),
    (
        "Live demo, accelerated against stock",
        "the demo with contour-instructed inference on and off (python -m edgeis.bench.demo_ab)",
        lambda d: "demo_runs" in d and "summary" in d,
        demo_ab_section,
    ),
    (
        "Batch calibration",
        "how often the server's start-up calibration picks the same batch limit "
        "(python -m edgeis.bench.calibration)",
        lambda d: "server_rule" in d and "reference_rule" in d,
        calibration_section,
    ),
    (
        "Acceleration a gain needs",
        "the share of the model's time at which the default system gains a given mean IoU "
        "over the old default (python -m edgeis.evaluation.ciia_sweep)",
        lambda d: "sweep" in d and "config" in d,
        ciia_sweep_section,
    ),
    (
        "Edge inference",
        "the model's time by variant (paper IV: anchor placement, RoI pruning) and batching",
        lambda d: "variants" in d and "batching" in d,
        bench_edge_section,
    ),
)
"""(title, what it measures, recogniser, renderer) of each kind of results file."""


def provenance_line(doc: Document, name: str) -> str:
    """ "Produced by `command` on CPU (N cores), date" for a document; ReportError without."""
    record = doc.get(PROVENANCE)
    if not isinstance(record, Mapping) or not {"command", "cpu", "cores", "date"} <= set(record):
        raise ReportError(f"{name}: no provenance (command, cpu, cores, date); rerun the command")
    load = record.get("load_1m")
    busy = f", load average {load:g} at its start" if load is not None else ""
    cores = f"{record['cores']} core" + ("" if record["cores"] == 1 else "s")
    identity = f"{record['cpu_id']}, " if record.get("cpu_id") else ""
    return (
        f"Produced by `{record['command']}` on {record['cpu']} ({identity}{cores}{busy}), "
        f"{record['date']}."
    )


def kind_of(path: Path, doc: Document) -> int:
    """The index in SECTIONS of the kind of results ``doc`` holds; ReportError if none."""
    for index, (_, _, matches, _) in enumerate(SECTIONS):
        if matches(doc):
            return index
    raise ReportError(f"{path.name}: not a results file edgeis report knows")


def section(path: Path, doc: Document) -> str:
    """The markdown section of one results file."""
    title, what, _, render_body = SECTIONS[kind_of(path, doc)]
    try:
        body = render_body(doc)
    except (KeyError, TypeError, IndexError, ZeroDivisionError) as error:
        raise ReportError(f"{path.name}: not a {title.lower()} result ({error!r})") from None
    link = f"[`{path.name}`](results/{path.name})"
    return (
        f"## {title}\n\n{what[0].upper()}{what[1:]}: {link}.\n"
        f"{provenance_line(doc, path.name)}\n\n{body}\n"
    )


def load(paths: Sequence[Path]) -> list[tuple[int, str, Path, Document]]:
    """(kind, name, path, document) of each results file, by kind, then name."""
    if not paths:
        raise ReportError("no results files")
    documents = []
    for path in paths:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise ReportError(f"{path}: cannot read as JSON ({error})") from error
        if not isinstance(doc, dict):
            raise ReportError(f"{path}: not a JSON object")
        documents.append((kind_of(path, doc), path.name, path, doc))
    return sorted(documents, key=lambda d: d[:2])


def render(paths: Sequence[Path]) -> str:
    """``docs/results.md`` from the results files ``paths``."""
    parts = [
        "# Results",
        "",
        "Generated by `edgeis report` from the JSON files in `docs/results/`; every table "
        "names the command that wrote its file and the machine it ran on. To refresh one, "
        "rerun its command, then `edgeis report`. Timings depend on the host and on what else "
        "runs there (the load average is given). Accuracy figures of the transfer evaluation, "
        "and of the simulator with fixed device costs (`--device-ms`), do not depend on the "
        "load: they repeat exactly on a host of the same CPU identity and library versions "
        "(both recorded); elsewhere they can differ, by up to about 0.01 per sequence in the "
        "transfer evaluation, as the vision and tensor libraries' floating-point results "
        "differ between CPUs and versions and a mask chained over many frames carries the "
        "difference.",
        "",
    ]
    for _, _, path, doc in load(paths):
        parts.append(section(path, doc))
    return "\n".join(parts)


BEGIN, END = "<!-- results:begin (edgeis report) -->", "<!-- results:end -->"


def _anchor(title: str) -> str:
    return "results.md#" + "".join(
        c for c in title.lower().replace(" ", "-") if c.isalnum() or c == "-"
    )


def headline_rows(documents: Sequence[tuple[int, Document]]) -> list[list[Any]]:
    """(what, figure, index in ``documents``) rows of the README's results table, one per
    results file that has a headline, each figure linking to its own section of results.md
    (``docs/`` relative; ``documents`` in the order ``render`` gives the sections, whose
    repeated titles take the anchors -1, -2, ... as Markdown renderers number them)."""
    rows = []
    seen: Counter[str] = Counter()
    for index, (kind, doc) in enumerate(documents):
        title = SECTIONS[kind][0]
        repeat = seen[title]
        seen[title] += 1
        link = f"docs/{_anchor(title)}" + (f"-{repeat}" if repeat else "")
        if title.startswith("Bundled model"):
            false = _number(doc["false_rate_75"], 3)
            text = f"mean IoU {_number(doc['mean_iou'], 3)}, false@0.75 {false}"
            text += f" on {doc['frames']} held-out frames"
        elif title == "Demo":
            clients = doc["clients"]
            text = (f"{_number(_mean([c['fps'] for c in clients]), 1)} fps, mean IoU "
                    f"{_number(_mean([c['mean_iou'] for c in clients]), 3)} over "
                    f"{len(clients)} devices")  # fmt: skip
        elif title == "Mask transfer":
            rows_ = [r for r in doc["results"] if "tracker" in r and "mean_iou" in r]
            means = {t: _mean([r["mean_iou"] for r in rows_ if r["tracker"] == t])
                     for t in dict.fromkeys(r["tracker"] for r in rows_)}  # fmt: skip
            kinds = sorted({_dataset_name(r["sequence"]) for r in rows_})
            text = f"mean IoU on {', '.join(kinds)} " + ", ".join(
                f"{t} {_number(v, 3)}" for t, v in means.items()
            )
        elif title == "Field deployment":
            single = doc["single_device"]
            config = doc["config"]
            servers = (
                "one edge server" if config["servers"] == 1 else f"{config['servers']} servers"
            )
            setting = (f"order {config['server']['order']}, pacing {config.get('pacing', 0):g}"
                       f"{_sending(config)}{_segmenter(config)}")  # fmt: skip
            length = f", {config['seconds']:g} s" if "seconds" in config else ""
            length += _first_seed(config)
            text = f"{config['devices']} devices on {servers}{length} ({setting}): mean IoU "
            text += ", ".join(
                f"{r['name']} {_number(r['mean_iou'], 3)} ({_number(single.get(r['name']), 3)}"
                " alone)" for r in doc["systems"]
            )  # fmt: skip
        elif title == "Replayed load":
            ok = [st for st in doc["stages"] if set(st["status_counts"]) == {"OK"}]
            top = max(ok, key=lambda st: st["clients"]) if ok else None
            text = (f"all OK up to {top['clients']} devices ({_number(top['offered_per_s'], 1)} "
                    f"requests/s, p99 {_number(top['latency_ms_p99'], 0)} ms)" if top
                    else "no stage answered everything")  # fmt: skip
        elif title == "System evaluation":
            config = doc.get("config", {})
            run = [config.get("mode", "eval"), _network_name(config.get("network"))]
            if config.get("ciia_factor") is not None:
                run.append(f"CIIA x {_number(config['ciia_factor'], 2)}")
            if config.get("send_size"):
                run.append(f"send size {config['send_size']}")
            if config.get("tile_qualities", "default") != "default":
                run.append(f"tiles {config['tile_qualities']}")
            if config.get("segmenter", "oracle") != "oracle":
                run.append(f"the edge running `{config['segmenter']}`")
            text = f"mean IoU ({', '.join(str(x) for x in run if x)}) " + ", ".join(
                f"{r['name']} {_number(r.get('mean_iou'), 3)}" for r in doc["systems"]
            )
        elif title == "Device per-frame cost":
            m = doc["summary"]
            text = (f"median {_number(m['predict_median_ms'], 1)} ms, "
                    f"{_number(m['median_ratio'], 2)} x one DIS-medium call (p95 "
                    f"{_number(m['p95_ratio'], 2)} x) on `{doc['source']}`")  # fmt: skip
        elif title == "Acceleration on full sequences":
            served = [t for t in doc["totals"] if t["name"] != "vanilla"]
            if not served:  # the stock run alone: nothing compared
                continue
            total = served[0]
            found = _found(total["found_within_two"], total["appeared"])
            stock = _found(total["reference_found_within_two"], total["appeared"])
            text = (f"model time {_number(total['model_time_ratio'], 3)} x stock, mask "
                    f"agreement {_number(total['agreement'], 3)} over {total['requests']} "
                    f"requests, new objects found within two results {found} (stock on the "
                    f"same requests {stock})")  # fmt: skip
        elif title == "Live demo, accelerated against stock":
            summary = doc["summary"]
            text = (f"model time {_number(summary['model_time_ratio'], 3)} x stock, mean IoU "
                    f"{_number(summary['accelerated']['mean_iou'], 3)} against "
                    f"{_number(summary['stock']['mean_iou'], 3)}")  # fmt: skip
        elif title == "Acceleration a gain needs":
            gain = doc["config"]["gain"]
            text = f"the model-time share for +{gain:g} mean IoU: " + ", ".join(
                f"{s['name']} on {_network_name(e['network'])} "
                f"{_number(s['share_for_gain'], 2)}"
                for e in doc["sweep"] for s in e["systems"]
            )  # fmt: skip
        elif title == "Batch calibration":
            picked = doc["server_rule"]["picked"]
            text = (f"batch {doc['chosen_over_all_rounds']} over all rounds; the server's rule "
                    f"picked it in {picked[str(doc['chosen_over_all_rounds'])]} of "
                    f"{sum(picked.values())} windows")  # fmt: skip
        else:
            variants = {v["name"]: v for v in doc["variants"]}
            base = doc["variants"][0]
            parts = [f"{name} {_number(v['total_ms'] / base['total_ms'], 2)} x {base['name']}"
                     for name, v in variants.items() if v is not base]  # fmt: skip
            text = ", ".join(parts) + f" ({_number(base['total_ms'], 1)} ms a frame)"
        rows.append([title, f"[{text}]({link})", index])
    return rows


README_RESULTS: tuple[str, ...] = (
    "model.json",
    "demo.json",
    "transfer-davis.json",
    "transfer.json",
    "vo-davis.json",
    "field-8-devices-order-need.json",
    "field-8-devices-eaar.json",
    "field-8-devices-edgeduet.json",
    "field-8-devices-model-send-auto.json",
    "field-16-devices-two-servers.json",
    "replay-ramp.json",
    "eval-sim.json",
    "eval-sim-defaults-lte.json",
    "accel-eval.json",
    "bench-edge.json",
)
"""The results files whose rows the README shows, in its order: one headline of each experiment
(the defaults against the baselines and the bounds); results.md has every file."""


def readme_block(documents: Sequence[tuple[int, str, Document]]) -> str:
    """The README's results table between its markers: the rows of the ``README_RESULTS`` files
    among ``documents`` ((kind, file name, document) in the order ``render`` gives them), and
    a last row that counts the others."""
    rows = {documents[row[2]][1]: row[:2]
            for row in headline_rows([(kind, doc) for kind, _, doc in documents])}  # fmt: skip
    shown = [rows[name] for name in README_RESULTS if name in rows]
    others = len(documents) - len(shown)
    if others:
        shown.append(["Every result", f"[{others} more results files](docs/results.md)"])
    table = _table(("result", "figures (each links to its command and machine)"), shown)
    return f"{BEGIN}\n{table}\n{END}"


def with_readme_block(readme: str, block: str) -> str:
    """``readme`` with the text between its results markers replaced by ``block``."""
    start, end = readme.find(BEGIN), readme.find(END)
    if start < 0 or end < start:
        raise ReportError(f"the README has no results markers ({BEGIN} ... {END})")
    return readme[:start] + block + readme[end + len(END) :]


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs", nargs="*", type=Path,
        help=f"results JSON files or folders (default: {RESULTS_DIR})",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, default=OUT, help="the markdown file to write")
    parser.add_argument(
        "--readme", type=Path, default=README,
        help="the README whose results table (between its markers) is rewritten",
    )  # fmt: skip
    parser.add_argument(
        "--check", action="store_true",
        help="write nothing; exit 1 when --out or the README's table is not up to date",
    )  # fmt: skip


def report_command(args: argparse.Namespace) -> int:
    """Run ``edgeis report``; 0 on success (with --check: 1 when a file is stale)."""
    paths: list[Path] = []
    for given in args.inputs or [RESULTS_DIR]:
        paths += sorted(given.glob("*.json")) if given.is_dir() else [given]
    text = render(paths)
    readme = args.readme.read_text(encoding="utf-8")
    new_readme = with_readme_block(readme, readme_block([(k, n, d) for k, n, _, d in load(paths)]))
    current = args.out.read_text(encoding="utf-8") if args.out.is_file() else ""
    if args.check:
        pairs = ((args.out, current, text), (args.readme, readme, new_readme))
        stale = [str(path) for path, old, new in pairs if old != new]
        if stale:
            print(f"edgeis report: stale: {', '.join(stale)}; run edgeis report", flush=True)
            return 1
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    args.readme.write_text(new_readme, encoding="utf-8")
    print(f"{args.out} and the table in {args.readme}: {len(paths)} results files")
    return 0
