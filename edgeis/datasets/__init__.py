"""Frame sources: synthetic scenes with full ground truth, DAVIS, KITTI, image folders, videos.

``open_source(spec)`` opens any of them. Modules: ``base`` (the frame and ground-truth
conventions, ``FrameSource``), ``spec`` (the spec strings), ``synthetic`` (seeded rendered
scenes), ``davis`` (DAVIS-2016 clips and masks), ``kitti`` (KITTI odometry images and poses),
``kitti_export`` (a source with true camera poses written as a KITTI odometry folder),
``folder`` (an image folder), ``video`` (a video file), ``files`` (listing and reading images,
shared by the file-backed sources), ``preload`` (first frames held in memory) and ``recent``
(the last frames kept for two readers).
"""

from edgeis.datasets.base import Frame, FrameSource, GroundTruth
from edgeis.datasets.davis import DavisSource
from edgeis.datasets.folder import FolderSource
from edgeis.datasets.kitti import KittiSource
from edgeis.datasets.spec import open_source
from edgeis.datasets.synthetic import SyntheticSource
from edgeis.datasets.video import VideoSource

__all__ = [
    "DavisSource",
    "FolderSource",
    "Frame",
    "FrameSource",
    "GroundTruth",
    "KittiSource",
    "SyntheticSource",
    "VideoSource",
    "open_source",
]
