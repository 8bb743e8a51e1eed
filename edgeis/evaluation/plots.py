"""The paper's figures (Section VI, Figs. 9-16) and the transfer sweep as PNG files, from the
JSON that ``edgeis eval`` and ``edgeis transfer-eval`` write.

Every function takes eval documents (``{"systems": [row, ...], "config": {...}}``, as
``edgeis eval --json`` writes them) or an ``edgeis bench edge --json`` result, writes one PNG
and returns its path. The numbers each figure shows are also stored in the PNG's text chunks
(``Title``; ``Description``: JSON of the plotted values), so a figure can be checked without
looking at it.

matplotlib is optional (``pip install 'edgeis[plots]'``); it is imported when a figure is
drawn, and only the object API with the Agg canvas is used (no pyplot, no global backend).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

Document = Mapping[str, Any]
Row = Mapping[str, Any]

ABLATION_SYSTEMS = ("edgeis", "edgeis-no-mamt", "edgeis-no-ciia", "edgeis-no-cfrs", "best-effort")
FRAME_BUDGET_MS = 1000.0 / 30.0  # a 30 fps camera's frame interval
THRESHOLDS = (0.5, 0.75)
FIGURE_SIZE_IN = (6.4, 4.0)
DPI = 120


class PlotError(ValueError):
    """A figure cannot be drawn from the data given (the message says what is missing)."""


def require_matplotlib() -> None:
    """Raise PlotError naming the install command when matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as error:
        raise PlotError(
            "plots need matplotlib, which is not installed: pip install 'edgeis[plots]'"
        ) from error


def _figure(
    rows: int = 1, columns: int = 1, size: tuple[float, float] = FIGURE_SIZE_IN
) -> tuple[Any, list[Any]]:
    """A matplotlib Figure on an Agg canvas and its axes (a flat list)."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, columns, squeeze=False)
    return figure, [a for line in axes for a in line]


def _save(figure: Any, path: Path, title: str, data: object) -> Path:
    """Write ``figure`` to ``path`` (PNG) with ``title`` and ``data`` in its text chunks."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.suptitle(title)
    figure.savefig(path, format="png", metadata={"Title": title, "Description": json.dumps(data)})
    return path


def read_plot_data(path: Path) -> tuple[str, object]:
    """(title, plotted values) stored in a PNG this module wrote."""
    from PIL import Image  # a matplotlib dependency

    with Image.open(path) as image:
        text = dict(image.text)  # type: ignore[attr-defined]
    return text["Title"], json.loads(text["Description"])


def _rows(document: Document, figure: str) -> list[Row]:
    rows = document.get("systems") if isinstance(document, Mapping) else None
    if not rows:
        raise PlotError(f"{figure}: the eval JSON has no systems")
    return list(rows)


def _value(row: Row, key: str, figure: str) -> Any:
    """``row[key]`` (JSON null as NaN), PlotError naming the figure, system and key if absent."""
    if key not in row:
        raise PlotError(
            f"{figure}: system {row.get('name', '?')!r} has no {key!r} "
            "(rerun edgeis eval with this version to record it)"
        )
    value = row[key]
    return math.nan if value is None else value


def _config(document: Document, key: str, figure: str) -> Any:
    config = document.get("config", {})
    if key not in config:
        raise PlotError(f"{figure}: the eval JSON's config has no {key!r}")
    return config[key]


def _subtitle(document: Document) -> str:
    config = document.get("config", {})
    parts = (config.get(k) for k in ("mode", "dataset", "network", "motion", "edge_profile"))
    return ", ".join(str(p) for p in parts if p)


def _finite(value: float) -> float | None:
    return None if isinstance(value, float) and math.isnan(value) else value


def cdf_from_histogram(histogram: Sequence[int]) -> tuple[list[float], list[float]]:
    """The empirical CDF of an IoU histogram (equal bins over [0, 1]) at the bin edges:
    (edges, share of samples below each edge), each of length bins + 1."""
    total = sum(histogram)
    if total <= 0:
        raise PlotError("the IoU histogram is empty (no objects were scored)")
    bins = len(histogram)
    edges = [k / bins for k in range(bins + 1)]
    below, shares = 0, [0.0]
    for count in histogram:
        below += count
        shares.append(below / total)
    return edges, shares


def plot_iou_cdf(document: Document, path: Path) -> Path:
    """Fig. 9: the CDF of per-object IoU, one line per system. Needs ``iou_histogram``."""
    figure_name = "Fig. 9"
    figure, (axes,) = _figure()
    data = {}
    for row in _rows(document, figure_name):
        histogram = _value(row, "iou_histogram", figure_name)
        if not histogram:
            raise PlotError(f"{figure_name}: system {row['name']!r} has an empty iou_histogram")
        edges, shares = cdf_from_histogram(histogram)
        below_075 = shares[round(0.75 * len(histogram))]
        axes.step(edges, shares, where="post", label=f"{row['name']} (false@0.75 {below_075:.1%})")
        data[row["name"]] = {"false_rate_075": below_075, "objects": sum(histogram)}
    for threshold in THRESHOLDS:
        axes.axvline(threshold, color="grey", linestyle="--", linewidth=0.8)
    axes.set(xlabel="IoU", ylabel="CDF (share of objects)", xlim=(0, 1), ylim=(0, 1.01))
    axes.set_title(_subtitle(document), fontsize=8)
    axes.legend(fontsize=7, loc="upper left")
    axes.grid(alpha=0.3)
    return _save(figure, path, "Fig. 9. Overall Performance Comparison (IoU CDF)", data)


def _grouped_bars(
    axes: Any, groups: Sequence[str], series: Mapping[str, Sequence[float]], *, percent: bool
) -> None:
    """Bars of ``series`` (name -> one value per group) side by side in each group."""
    width = 0.8 / max(len(series), 1)
    for n, (name, values) in enumerate(series.items()):
        xs = [g + (n - (len(series) - 1) / 2) * width for g in range(len(groups))]
        heights = [0.0 if math.isnan(v) else v * (100 if percent else 1) for v in values]
        bars = axes.bar(xs, heights, width, label=name)
        axes.bar_label(bars, fmt="%.0f" if percent else "%.2f", fontsize=6, padding=1)
    axes.set_xticks(range(len(groups)), groups)
    axes.grid(axis="y", alpha=0.3)


def _by_condition(
    documents: Sequence[Document], condition: str, key: str, figure: str
) -> tuple[list[str], dict[str, list[float]]]:
    """(condition values, system -> ``key`` per condition) over documents of one condition each."""
    if not documents:
        raise PlotError(f"{figure}: no eval results given")
    groups = [str(_config(d, condition, figure)) for d in documents]
    names: list[str] = []
    for document in documents:
        names += [r["name"] for r in _rows(document, figure) if r["name"] not in names]
    series = {name: [math.nan] * len(groups) for name in names}
    for g, document in enumerate(documents):
        for row in _rows(document, figure):
            series[row["name"]][g] = float(_value(row, key, figure))
    return groups, series


def plot_false_rate_by_network(documents: Sequence[Document], path: Path) -> Path:
    """Fig. 10: false rate at IoU 0.75 per system, grouped by network (one document each)."""
    groups, series = _by_condition(documents, "network", "false_rate_075", "Fig. 10")
    figure, (axes,) = _figure()
    _grouped_bars(axes, groups, series, percent=True)
    axes.set(xlabel="network", ylabel="false rate at IoU 0.75 (%)")
    axes.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    rates = {k: list(map(_finite, v)) for k, v in series.items()}
    data = {"networks": groups, "false_rate_075": rates}
    return _save(figure, path, "Fig. 10. Performance with Network Conditions", data)


def plot_latency_accuracy(document: Document, path: Path) -> Path:
    """Fig. 11: device per-frame latency (median, p95 whisker) and mean IoU per system."""
    figure_name = "Fig. 11"
    rows = _rows(document, figure_name)
    names = [r["name"] for r in rows]
    p50 = [float(_value(r, "device_ms_p50", figure_name)) for r in rows]
    p95 = [float(_value(r, "device_ms_p95", figure_name)) for r in rows]
    ious = [float(_value(r, "mean_iou", figure_name)) for r in rows]
    figure, (latency, accuracy) = _figure(1, 2, size=(9.0, 4.0))
    xs = range(len(names))
    heights = [0.0 if math.isnan(v) else v for v in p50]
    whiskers = [
        0.0 if math.isnan(b - a) else max(0.0, b - a) for a, b in zip(p50, p95, strict=True)
    ]
    latency.bar_label(latency.bar(xs, heights, color="tab:blue"), fmt="%.1f", fontsize=6)
    latency.errorbar(
        xs, heights, yerr=[[0.0] * len(names), whiskers], fmt="none", ecolor="black", capsize=3
    )
    latency.axhline(FRAME_BUDGET_MS, color="red", linestyle="--", linewidth=0.8,
                    label="30 fps budget")  # fmt: skip
    latency.set(ylabel="device ms per frame (p50, p95)")
    latency.legend(fontsize=7)
    accuracy.bar_label(
        accuracy.bar(xs, [0 if math.isnan(v) else v for v in ious], color="tab:green"),
        fmt="%.2f", fontsize=6,
    )  # fmt: skip
    accuracy.set(ylabel="mean IoU", ylim=(0, 1))
    for axes in (latency, accuracy):
        axes.set_xticks(list(xs), names, rotation=30, ha="right", fontsize=7)
        axes.grid(axis="y", alpha=0.3)
    latency.set_title(_subtitle(document), fontsize=8)
    data = {
        n: {"device_ms_p50": _finite(a), "device_ms_p95": _finite(b), "mean_iou": _finite(c)}
        for n, a, b, c in zip(names, p50, p95, ious, strict=True)
    }
    return _save(figure, path, "Fig. 11. Overall Latency Comparison", data)


def _plot_condition(
    documents: Sequence[Document],
    path: Path,
    *,
    condition: str,
    label: str,
    title: str,
    figure_name: str,
    relabel: Mapping[str, str] | None = None,
) -> Path:
    """Mean IoU and false rate at 0.75 per system over one condition (motion, scene)."""
    groups, ious = _by_condition(documents, condition, "mean_iou", figure_name)
    _, false = _by_condition(documents, condition, "false_rate_075", figure_name)
    groups = [relabel.get(g, g) if relabel else g for g in groups]
    figure, (left, right) = _figure(1, 2, size=(9.0, 4.0))
    _grouped_bars(left, groups, ious, percent=False)
    left.set(xlabel=label, ylabel="mean IoU", ylim=(0, 1))
    _grouped_bars(right, groups, false, percent=True)
    right.set(xlabel=label, ylabel="false rate at IoU 0.75 (%)")
    right.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    data = {
        "groups": groups,
        "mean_iou": {k: list(map(_finite, v)) for k, v in ious.items()},
        "false_rate_075": {k: list(map(_finite, v)) for k, v in false.items()},
    }
    return _save(figure, path, title, data)


def plot_camera_speed(documents: Sequence[Document], path: Path) -> Path:
    """Fig. 12: mean IoU and false rate per camera speed (one document per ``--motion``)."""
    return _plot_condition(
        documents, path, condition="motion", label="camera speed",
        title="Fig. 12. Impact of Movement Speeds", figure_name="Fig. 12",
    )  # fmt: skip


def plot_scene_difficulty(documents: Sequence[Document], path: Path) -> Path:
    """Fig. 13: mean IoU and false rate per scene (one document per synthetic preset)."""
    relabel = {d["config"]["dataset"]: d["config"]["dataset"].removeprefix("synthetic:")
               for d in documents if "dataset" in d.get("config", {})}  # fmt: skip
    return _plot_condition(
        documents, path, condition="dataset", label="scene", relabel=relabel,
        title="Fig. 13. Impact of Scene Complexities", figure_name="Fig. 13",
    )  # fmt: skip


def plot_inference_breakdown(bench: Document, path: Path) -> Path:
    """Fig. 14: RPN, second-stage ("inference": box and mask heads) and other ms per frame,
    stacked, per variant of ``edgeis bench edge --json``."""
    figure_name = "Fig. 14"
    variants = bench.get("variants") if isinstance(bench, Mapping) else None
    if not variants:
        raise PlotError(f"{figure_name}: the edge bench JSON has no variants")
    names = [str(_value(v, "name", figure_name)) for v in variants]
    rpn = [float(_value(v, "rpn_ms", figure_name)) for v in variants]
    heads = [float(_value(v, "heads_ms", figure_name)) for v in variants]
    total = [float(_value(v, "total_ms", figure_name)) for v in variants]
    other = [max(0.0, t - r - h) for t, r, h in zip(total, rpn, heads, strict=True)]
    figure, (axes,) = _figure()
    xs = range(len(names))
    axes.bar(xs, rpn, label="RPN")
    axes.bar(xs, heads, bottom=rpn, label="inference (box + mask heads)")
    axes.bar(xs, other, bottom=[r + h for r, h in zip(rpn, heads, strict=True)],
             label="other (backbone, transforms)")  # fmt: skip
    base = total[0] if total and total[0] > 0 else math.nan
    for x, t in zip(xs, total, strict=True):
        axes.annotate(f"{t:.0f} ms ({t / base:.2f}x)", (x, t), ha="center", va="bottom", fontsize=7)
    axes.set_xticks(list(xs), names)
    axes.set(ylabel="ms per frame (median)")
    axes.set_title(str(bench.get("device", "")), fontsize=8)
    axes.legend(fontsize=7)
    axes.grid(axis="y", alpha=0.3)
    data = {n: {"rpn_ms": r, "heads_ms": h, "other_ms": o, "total_ms": t}
            for n, r, h, o, t in zip(names, rpn, heads, other, total, strict=True)}  # fmt: skip
    return _save(figure, path, "Fig. 14. Effectiveness of Model Acceleration", data)


def plot_resources(document: Document, path: Path, *, system: str = "edgeis") -> Path:
    """Fig. 15: the device's CPU (%) and memory (RSS, MiB) over time for ``system``, one line
    per run. Needs ``resources`` with at least one sample (runs of 1 s or more)."""
    figure_name = "Fig. 15"
    rows = {r["name"]: r for r in _rows(document, figure_name)}
    if system not in rows:
        raise PlotError(f"{figure_name}: no system {system!r} in the eval JSON; has {sorted(rows)}")
    runs = _value(rows[system], "resources", figure_name)
    series = [s for s in runs if s and s.get("t_s")]
    if not series:
        raise PlotError(
            f"{figure_name}: system {system!r} has no resource samples (runs shorter than 1 s?)"
        )
    figure, (cpu, memory) = _figure(2, 1, size=(6.4, 5.0))
    for n, run in enumerate(series):
        for key in ("cpu_percent", "rss_mb"):
            if len(run.get(key, ())) != len(run["t_s"]):
                raise PlotError(f"{figure_name}: run {n} of {system!r} has no {key!r} column")
        cpu.plot(run["t_s"], run["cpu_percent"], marker=".", label=f"run {n}")
        memory.plot(run["t_s"], run["rss_mb"], marker=".", label=f"run {n}")
    peak_cpu = max(max(run["cpu_percent"]) for run in series)
    cpu.set(ylabel="CPU (% of one core)", ylim=(0, max(100.0, peak_cpu * 1.05)))
    peak_rss = max(max(run["rss_mb"]) for run in series)
    # from zero: a flat line must look flat, not zoomed into a fraction of a MiB
    memory.set(xlabel="time since start (s)", ylabel="memory (RSS, MiB)",
               ylim=(0, max(peak_rss * 1.15, 1.0)))  # fmt: skip
    memory.ticklabel_format(axis="y", useOffset=False, style="plain")
    for axes in (cpu, memory):
        axes.grid(alpha=0.3)
    cpu.legend(fontsize=7)
    mode = document.get("config", {}).get("mode")
    cpu.set_title(
        f"{system}, {_subtitle(document)}"
        + (
            "\nsim: device-thread busy share of each virtual second, process RSS"
            if mode == "sim"
            else ""
        ),
        fontsize=8,
    )
    data = {
        "system": system,
        "runs": len(series),
        "samples": [len(s["t_s"]) for s in series],
        "cpu_percent_mean": [sum(s["cpu_percent"]) / len(s["cpu_percent"]) for s in series],
        "rss_mb_max": [max(s["rss_mb"]) for s in series],
    }
    return _save(figure, path, "Fig. 15. CPU and Memory Usages on Device", data)


def plot_ablation(documents: Sequence[Document], path: Path) -> Path:
    """Fig. 16: mean IoU of ``edgeis``, each ablation and the best-effort baseline, per network
    (one document each, holding every one of ``ABLATION_SYSTEMS``)."""
    figure_name = "Fig. 16"
    for document in documents:
        present = {r["name"] for r in _rows(document, figure_name)}
        missing = [s for s in ABLATION_SYSTEMS if s not in present]
        if missing:
            raise PlotError(f"{figure_name}: the eval JSON lacks the systems {missing}")
    groups, series = _by_condition(documents, "network", "mean_iou", figure_name)
    series = {name: series[name] for name in ABLATION_SYSTEMS}
    figure, (axes,) = _figure(size=(7.5, 4.0))
    _grouped_bars(axes, groups, series, percent=False)
    full = series["edgeis"]
    base = series["best-effort"]
    loss = {
        name: [_finite((f - v) / f) if f and not math.isnan(f) else None
               for f, v in zip(full, values, strict=True)]
        for name, values in series.items() if name != "edgeis"
    }  # fmt: skip
    gain = [_finite((f - b) / b) if b else None for f, b in zip(full, base, strict=True)]
    axes.set(xlabel="network", ylabel="mean IoU", ylim=(0, 1.05))
    axes.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes.set_title(
        "edgeis over best-effort: "
        + ", ".join(f"{g} {v:+.0%}" for g, v in zip(groups, gain, strict=True) if v is not None),
        fontsize=8,
    )
    data = {
        "networks": groups,
        "mean_iou": {k: list(map(_finite, v)) for k, v in series.items()},
        "loss_vs_edgeis": loss,
        "edgeis_gain_vs_best_effort": gain,
    }
    return _save(figure, path, "Fig. 16. Effectiveness of each Component", data)


def plot_transfer_sweep(
    curves: Mapping[str, Sequence[float]], path: Path, *, title_detail: str = ""
) -> Path:
    """``edgeis transfer-eval --sweep``: mean IoU against frames since the edge result, one line
    per tracker (``curves``: tracker -> IoU at distance 1, 2, ...; NaN where no frame was
    scored)."""
    if not curves:
        raise PlotError("transfer sweep: no tracker results to plot")
    figure, (axes,) = _figure()
    for name, curve in curves.items():
        points = [(d + 1, v) for d, v in enumerate(curve) if _finite(v) is not None]
        if points:
            axes.plot(*zip(*points, strict=True), marker=".", markersize=3, label=name)
    axes.set(xlabel="frames since the edge result", ylabel="mean IoU", ylim=(0, 1.0))
    axes.set_xlim(left=0)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=7)
    if title_detail:
        axes.set_title(title_detail, fontsize=8)
    data = {name: [_finite(v) for v in curve] for name, curve in curves.items()}
    return _save(figure, path, "Mask transfer accuracy against distance from the keyframe", data)


def eval_figures(document: Document, directory: Path) -> tuple[list[Path], list[str]]:
    """The figures one eval JSON supports (Figs. 9, 11, 15 and, when it holds every ablation
    system, 16), written to ``directory``; (paths written, figures skipped and why)."""
    directory = Path(directory)
    names = {r["name"] for r in _rows(document, "eval")}
    written = [
        plot_iou_cdf(document, directory / "fig09_iou_cdf.png"),
        plot_latency_accuracy(document, directory / "fig11_latency_accuracy.png"),
    ]
    skipped = []
    resource_system = "edgeis" if "edgeis" in names else sorted(names)[0]
    try:
        written.append(
            plot_resources(document, directory / "fig15_resources.png", system=resource_system)
        )
    except PlotError as error:
        skipped.append(f"fig15: {error}")
    if all(s in names for s in ABLATION_SYSTEMS):
        written.append(plot_ablation([document], directory / "fig16_ablation.png"))
    else:
        skipped.append(f"fig16: needs the systems {', '.join(ABLATION_SYSTEMS)}")
    return written, skipped
