"""``SyntheticSource``: a generated scene and camera walk rendered on demand, frame by frame.

Spec: ``synthetic:<preset>[:seed=N][:motion=slow|medium|fast][:frames=N]`` (defaults seed=0,
motion=medium, frames=900). Frame i is rendered at time ``i / fps`` as a pure function of the spec
and i: no state carries from one frame to the next, so frames come in any order, from any
thread, bit-identical every time. The number of frames only sets the length: a shorter sequence
is a prefix of a longer one with the same other options.

Camera: 640 x 480 pinhole, fx = fy = 525 px, principal point at the image centre, 30 fps.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from edgeis.camera import CameraIntrinsics
from edgeis.datasets.base import Frame, GroundTruth, check_index
from edgeis.datasets.synthetic.render import Layer, Renderer, RenderResult
from edgeis.datasets.synthetic.scene import (
    CLASS_NAMES,
    PRESETS,
    face_shade,
    generate_scene,
    make_trajectory,
)
from edgeis.datasets.synthetic.trajectory import MOTIONS

WIDTH, HEIGHT, FOCAL_PX, FPS = 640, 480, 525.0, 30.0
ROOM_DEPTH_BANDS_M = (4.0, 8.0)  # floor and walls get a texture level per depth band


@dataclass(frozen=True)
class SyntheticSpec:
    """The options of a synthetic source; ``ref`` is their canonical spec string."""

    preset: str
    seed: int = 0
    motion: str = "medium"
    frames: int = 900

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(
                f"unknown synthetic preset {self.preset!r}; choose one of {sorted(PRESETS)}"
            )
        if self.motion not in MOTIONS:
            raise ValueError(
                f"unknown synthetic motion {self.motion!r}; choose one of {sorted(MOTIONS)}"
            )
        if self.seed < 0:
            raise ValueError(f"synthetic seed must be >= 0, got {self.seed}")
        if self.frames < 1:
            raise ValueError(f"synthetic frames must be >= 1, got {self.frames}")

    @classmethod
    def parse(cls, spec: str) -> SyntheticSpec:
        """Parse ``synthetic:<preset>[:seed=N][:motion=M][:frames=N]``."""
        scheme, _, rest = spec.partition(":")
        if scheme != "synthetic" or not rest:
            raise ValueError(
                f"bad synthetic spec {spec!r}: expected 'synthetic:<preset>[:key=value]...'"
            )
        preset, *options = rest.split(":")
        values: dict[str, object] = {}
        for option in options:
            key, sep, value = option.partition("=")
            if not sep or key not in ("seed", "motion", "frames"):
                raise ValueError(
                    f"bad option {option!r} in synthetic spec {spec!r}: "
                    "expected seed=N, motion=slow|medium|fast or frames=N"
                )
            if key in values:
                raise ValueError(f"option {key!r} given twice in synthetic spec {spec!r}")
            if key == "motion":
                values[key] = value
            else:
                try:
                    values[key] = int(value)
                except ValueError:
                    raise ValueError(
                        f"option {key}={value!r} in synthetic spec {spec!r} is not an integer"
                    ) from None
        return cls(preset, **values)  # type: ignore[arg-type]

    @property
    def ref(self) -> str:
        return f"synthetic:{self.preset}:seed={self.seed}:motion={self.motion}:frames={self.frames}"


def lasting(spec: str, seconds: float) -> str:
    """The synthetic ``spec`` long enough for a run of ``seconds``: as given when its frames
    last that long, else with the frames the run needs (at ``FPS``), unless it names its frames.
    ValueError for a spec that is not synthetic, or whose named frames end before the run."""
    parsed = SyntheticSpec.parse(spec)
    needed = math.ceil(seconds * FPS - 1e-9)
    if parsed.frames >= needed:
        return spec
    if any(option.startswith("frames=") for option in spec.split(":")[2:]):
        raise ValueError(
            f"{spec}: its {parsed.frames} frames last {parsed.frames / FPS:g} s, shorter than "
            f"the run's {seconds:g} s; give more frames, fewer seconds, or leave frames= out"
        )
    return dataclasses.replace(parsed, frames=needed).ref


class SyntheticSource:
    """Frames of a generated scene with full ground truth: instances, depth, camera and object
    poses. Scene generation (textures included) happens once, in the constructor (~0.4 s).
    """

    class_names = CLASS_NAMES

    def __init__(
        self, preset: str = "medium", *, seed: int = 0, motion: str = "medium", frames: int = 900
    ) -> None:
        self.spec = SyntheticSpec(preset, seed, motion, frames)
        self.ref = self.spec.ref
        self.fps = FPS
        self.intrinsics = CameraIntrinsics(
            fx=FOCAL_PX,
            fy=FOCAL_PX,
            cx=(WIDTH - 1) / 2,
            cy=(HEIGHT - 1) / 2,
            width=WIDTH,
            height=HEIGHT,
        )
        self.scene = generate_scene(preset, seed)
        self.trajectory = make_trajectory(self.scene, motion)
        self.renderer = Renderer(self.intrinsics)
        for mesh in [self.scene.room, *(o.mesh for o in self.scene.objects)]:
            _ = mesh.pyramids  # build texture pyramids now rather than in the first frame

    @classmethod
    def from_spec(cls, spec: str) -> SyntheticSource:
        s = SyntheticSpec.parse(spec)
        return cls(s.preset, seed=s.seed, motion=s.motion, frames=s.frames)

    def __len__(self) -> int:
        return self.spec.frames

    def __repr__(self) -> str:
        return f"SyntheticSource({self.ref!r})"

    @property
    def classes(self) -> dict[int, int]:
        """Instance id -> class id of every object in the scene."""
        return {o.instance_id: o.class_id for o in self.scene.objects}

    def T_cw(self, index: int) -> np.ndarray:
        """(4, 4) world -> camera at frame ``index``."""
        return self.trajectory.T_cw(index / self.fps)

    def object_poses(self, index: int) -> dict[int, np.ndarray]:
        """Instance id -> (4, 4) T_wo at frame ``index``."""
        t = index / self.fps
        return {o.instance_id: o.motion.T_wo(t) for o in self.scene.objects}

    def render(self, T_cw: np.ndarray, object_poses: dict[int, np.ndarray]) -> RenderResult:
        """Render the scene seen from ``T_cw`` with objects at ``object_poses`` (id -> T_wo)."""
        layers = [Layer(self.scene.room, T_cw, depth_test=False, depth_bands=ROOM_DEPTH_BANDS_M)]
        order = []
        for obj in self.scene.objects:
            T_wo = object_poses[obj.instance_id]
            T_co = T_cw @ T_wo
            shade = None if obj.shaded else face_shade(obj.mesh.normals @ T_wo[:3, :3].T)
            order.append((T_co[2, 3], Layer(obj.mesh, T_co, obj.instance_id, shade)))
        order.sort(key=lambda item: item[0])  # near to far: hidden faces skip texturing
        layers += [layer for _, layer in order]
        return self.renderer.render(layers)

    def frame(self, index: int) -> Frame:
        index = check_index(index, len(self), self.ref)
        T_cw = self.T_cw(index)
        poses = self.object_poses(index)
        result = self.render(T_cw, poses)
        truth = GroundTruth(
            instance_map=result.labels,
            classes=self.classes,
            depth=result.depth(),
            T_cw=T_cw,
            object_poses=poses,
        )
        return Frame(index=index, time_s=index / self.fps, image=result.image, truth=truth)
