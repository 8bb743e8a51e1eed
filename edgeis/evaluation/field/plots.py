"""Figures of ``edgeis field`` (matplotlib): IoU and mask age against the device count per
system, and each device's IoU in the main run."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def draw_field(document: dict, folder: Path) -> list[Path]:
    """Write the figures ``document`` (an ``edgeis field`` JSON) supports into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    ramp = document.get("ramp", [])
    counts = sorted({r["devices"] for r in ramp})
    if len(counts) > 1:
        fig, (iou_axis, age_axis) = plt.subplots(1, 2, figsize=(10, 4))
        for name in dict.fromkeys(r["system"] for r in ramp):
            rows = sorted((r for r in ramp if r["system"] == name), key=lambda r: r["devices"])
            x = [r["devices"] for r in rows]
            iou_axis.plot(x, [r["mean_iou"] for r in rows], marker="o", label=name)
            age_axis.plot(x, [r["mask_age_ms_p50"] for r in rows], marker="o", label=name)
        for axis, label in ((iou_axis, "mean IoU"), (age_axis, "mask age p50 (ms)")):
            axis.set_xscale("log", base=2)
            axis.set_xticks(counts, [str(c) for c in counts])
            axis.set_xlabel("devices sharing the edge")
            axis.set_ylabel(label)
            axis.grid(alpha=0.3)
        iou_axis.set_ylim(0, 1)
        iou_axis.legend()
        fig.tight_layout()
        path = folder / "field_ramp.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    systems = document["systems"]
    if systems:
        names = [d["name"] for d in systems[0]["devices"]]
        width = 0.8 / len(systems)
        fig, axis = plt.subplots(figsize=(max(6, len(names) * 0.9), 4))
        for k, system in enumerate(systems):
            ious = [d["mean_iou"] or 0.0 for d in system["devices"]]
            axis.bar([i + k * width for i in range(len(names))], ious, width, label=system["name"])
        networks = [d["network"] for d in systems[0]["devices"]]
        axis.set_xticks([i + width * (len(systems) - 1) / 2 for i in range(len(names))],
                        [f"{n}\n{net}" for n, net in zip(names, networks, strict=True)],
                        fontsize=8)  # fmt: skip
        axis.set_ylabel("mean IoU")
        axis.set_ylim(0, 1)
        axis.legend(fontsize=8)
        axis.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        path = folder / "field_devices.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written
