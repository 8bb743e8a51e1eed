"""``edgeis bench encode``: runs end to end and writes the JSON shape the issue asks for."""

from __future__ import annotations

import json

from edgeis.cli import main


def run_bench(tmp_path, *extra: str) -> dict:
    out = tmp_path / "encode.json"
    argv = ["bench", "encode", "--frames", "1", "--json", str(out), *extra]
    assert main(argv) == 0
    return json.loads(out.read_text())


def test_bench_encode_writes_codec_rows_and_reply_sizes(tmp_path):
    result = run_bench(tmp_path, "--davis", "none")
    names = [row["name"] for row in result["codecs"]]
    assert names[:2] == ["uncompressed", "jpeg-q90"]
    assert {"jpeg-tiles", "webp-tiles", "jpeg-lowpass"} <= set(names)
    for row in result["codecs"]:
        assert set(row) >= {"name", "bytes", "encode_ms", "decode_ms", "iou"}
        assert row["bytes"] > 0 and 0.0 <= row["iou"] <= 1.0
    by_name = {row["name"]: row for row in result["codecs"]}
    assert by_name["jpeg-tiles"]["bytes"] < by_name["jpeg-q90"]["bytes"]
    # the frame at the model's input size (0.44 x the pixels of a 640 x 480 one) costs fewer
    # bytes, and its masks, scaled back, are scored at the captured size
    assert by_name["jpeg-tiles-model"]["bytes"] < 0.8 * by_name["jpeg-tiles"]["bytes"]
    assert by_name["jpeg-tiles-model"]["iou"] > 0.5
    assert result["weights"] is None and result["iou_measure"].startswith("GrabCut")
    assert result["verdict"]["jpeg-tiles"]["bytes_ratio"] < 1.0
    sizes = {r["epsilon_px"]: r["bytes"] for r in result["replies"]}
    assert sizes[1.0] < sizes[0.0]


def test_bench_encode_covers_davis_when_present(tmp_path, shared_data):
    result = run_bench(
        tmp_path, "--davis", str(shared_data / "davis2016"), "--davis-sequences", "blackswan",
        "--davis-frames", "1",
    )  # fmt: skip
    (davis,) = [s for s in result["sources"] if s["source"].startswith("davis:")]
    assert davis["frames"] == 1 and davis["codecs"][0]["name"] == "uncompressed"
    assert all(row["decode_ms"] >= 0 for row in davis["codecs"])
