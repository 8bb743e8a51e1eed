"""The overlay: labels and HUD drawn, H.264 MP4 at the capture times, a bounded writer queue."""

from __future__ import annotations

import threading

import av
import numpy as np
import pytest

import edgeis.client.overlay as overlay
from edgeis.client.interfaces import TrackedMask
from edgeis.client.overlay import Hud, OverlayWriter, draw_overlay


def _mask(height: int, width: int, box: tuple[int, int, int, int]) -> np.ndarray:
    mask = np.zeros((height, width), bool)
    x0, y0, x1, y1 = box
    mask[y0:y1, x0:x1] = True
    return mask


def _tracked(instance_id: int, box: tuple[int, int, int, int], method: str) -> TrackedMask:
    return TrackedMask(instance_id=instance_id, class_id=1, score=0.9, mask=_mask(120, 160, box),
                       source_frame=0, method=method)  # fmt: skip


def test_labels_sit_on_a_filled_background_and_the_hud_bar_is_drawn():
    image = np.full((120, 160, 3), 128, np.uint8)
    shown = [_tracked(0, (40, 60, 100, 110), "vo")]
    plain = draw_overlay(image, shown, ["background", "box"])
    with_hud = draw_overlay(image, shown, ["background", "box"],
                            Hud(frame=7, fps=9.4, mask_age_ms=120.0, link="lte"))  # fmt: skip
    color = overlay._PALETTE[0]
    label_area = plain[36:58, 40:100].reshape(-1, 3)  # above the object: its label box
    assert (label_area == color).all(axis=1).mean() > 0.5  # mostly the object's colour
    assert np.array_equal(plain[60:, :], with_hud[60:, :])  # the HUD touches only the top bar
    assert with_hud[:20].mean() < plain[:20].mean()  # the bar is darkened
    assert (image == 128).all()  # drawn on a copy
    assert Hud(frame=7, fps=9.4, mask_age_ms=None, link="").text() == (
        "frame 7   9.4 fps   mask age -"
    )


def _decode(path) -> tuple[list[float], float, str, tuple[int, int]]:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        times = [float(frame.pts * frame.time_base) for frame in container.decode(stream)]
        duration = float(container.duration / av.time_base)
        return times, duration, stream.codec_context.name, (stream.width, stream.height)


def test_mp4_is_h264_at_the_capture_times(tmp_path):
    path = tmp_path / "out.mp4"
    fps = 30.0
    writer = OverlayWriter(
        video_path=path,
        png_dir=None,
        fps=fps,
        class_names=["bg", "box"],
        link="direct",
        queue_frames=64,
    )  # fmt: skip  (none dropped here)
    # the device processed every third camera frame of 5 s: 50 frames, stamped at capture time
    indices = list(range(0, 150, 3))
    image = np.zeros((121, 161, 3), np.uint8)  # odd sizes: cropped to even for yuv420p
    for i in indices:
        image = image.copy()
        image[:, :] = (i % 255, 40, 90)
        assert writer.submit(i, image, [], capture_s=i / fps, mask_age_ms=None)
    writer.close()
    times, duration, codec, size = _decode(path)
    assert codec == "h264" and size == (160, 120)
    assert len(times) == len(indices)
    assert times == pytest.approx([i / fps for i in indices], abs=1e-3)
    run_s = (indices[-1] + 3) / fps  # the last processed frame is shown until the next one
    assert abs(duration - run_s) <= 3 / fps  # within one processed frame of the run's time


def test_a_slow_writer_drops_overlay_frames_not_device_frames(tmp_path, monkeypatch):
    release = threading.Event()
    real_write = OverlayWriter._write

    def slow_write(self, job):
        release.wait(10)
        real_write(self, job)

    monkeypatch.setattr(OverlayWriter, "_write", slow_write)
    writer = OverlayWriter(video_path=None, png_dir=tmp_path / "png", fps=10.0, queue_frames=2)
    image = np.zeros((40, 40, 3), np.uint8)
    accepted = [writer.submit(i, image, [], capture_s=i / 10, mask_age_ms=None) for i in range(8)]
    # every call returned at once: the queue holds two, the writer at most one more; the rest
    # were dropped
    assert accepted[:2] == [True, True] and not any(accepted[3:])
    assert writer.dropped == accepted.count(False) >= 5
    release.set()
    writer.close()
    assert writer.written == 8 - writer.dropped
    assert len(list((tmp_path / "png").glob("*.png"))) == writer.written


def test_an_unwritable_video_path_is_an_os_error_at_close(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OSError):
        writer = OverlayWriter(video_path=blocker / "out.mp4", png_dir=None, fps=10.0)
        writer.submit(0, np.zeros((40, 40, 3), np.uint8), [], capture_s=0.0, mask_age_ms=None)
        writer.close()


async def test_a_device_run_writes_an_mp4_of_its_length(tmp_path):
    from edgeis.client.config import ClientConfig
    from edgeis.client.device import DeviceClient
    from edgeis.transport import MemoryNetwork
    from tests.test_client import SquareScene

    config = ClientConfig(client_id="dev-v", server_wait_s=0.0, video_out=tmp_path / "run.mp4")
    device = DeviceClient(config, source=SquareScene(), connector=MemoryNetwork().open)
    report = await device.run(2.0)
    times, duration, codec, _ = _decode(tmp_path / "run.mp4")
    assert codec == "h264" and 0 < len(times) <= report.frames
    assert times == sorted(times) and times[-1] <= 2.0
    frame_s = 2.0 / len(times)
    assert abs(duration - report.seconds) <= max(frame_s, 1 / 30) + 1e-3  # plays for the run


def test_labels_of_objects_at_one_place_do_not_cover_each_other():
    image = np.full((120, 160, 3), 128, np.uint8)
    shown = [_tracked(0, (40, 60, 100, 110), "vo"), _tracked(1, (42, 61, 100, 110), "flow")]
    out = draw_overlay(image, shown, ["background", "box"])
    first, second = overlay._PALETTE[0], overlay._PALETTE[1]
    rows_first = {y for y in range(120) if ((out[y] == first).all(axis=1)).sum() > 30}
    rows_second = {y for y in range(120) if ((out[y] == second).all(axis=1)).sum() > 30}
    assert rows_first and rows_second and not rows_first & rows_second  # stacked, not on top


def test_a_label_at_the_top_edge_goes_below_the_hud_bar():
    image = np.full((120, 160, 3), 128, np.uint8)
    shown = [_tracked(0, (40, 0, 100, 110), "edge")]
    out = draw_overlay(image, shown, ["background", "box"], Hud(1, 30.0, 0.0, ""))
    color = overlay._PALETTE[0]
    rows = [y for y in range(120) if ((out[y] == color).all(axis=1)).sum() > 30]
    assert rows and min(rows) >= 22  # under the bar, not hidden by it
