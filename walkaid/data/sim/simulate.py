"""A simulated walk end to end: building -> walker -> swaying camera -> frames + truth -> walk folder.

:func:`simulate_walk` is what the CLI, the demo and tests call; :func:`render_walk` yields the
frames and rows without writing anything; :func:`benchmark` measures rendering speed.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from walkaid.data.sim import WALKERS
from walkaid.data.sim.building import Building
from walkaid.data.sim.camera import FisheyeLens
from walkaid.data.sim.generate import BuildingSettings, generate_building, straight_corridor
from walkaid.data.sim.render import CameraPose, Renderer, RenderSettings
from walkaid.data.sim.truth import GroundTruth, TruthSettings
from walkaid.data.sim.walker import WalkerSettings, WalkerTrack, simulate_walker
from walkaid.data.sim.wearer import WearerSettings, simulate_wearer
from walkaid.data.walk import META_FILE, CameraModel, TruthRow, WalkMeta
from walkaid.data.walk_writer import WalkWriter

log = logging.getLogger(__name__)

STEREO_BASELINE_M = 0.115
# The wearer's buildings: long corridors and hazards on the way, each object leaving room to pass, at a
# density that leaves over half of a walk clear (see walkaid.data.sim.wearer).
WEARER_BUILDING = BuildingSettings(main_length_m=(45.0, 70.0), branch_length_m=(12.0, 22.0), hazards=(6, 10),
                                   passage_m=0.9, distinct_hazards=True)


@dataclass(frozen=True)
class SimSettings:
    """One simulated walk: length, frame rate, image size, camera mount, stereo, depth, who walks.

    ``building`` None means the walker's own kind of building (:data:`WEARER_BUILDING` for the wearer).
    """

    seconds: float = 60.0
    fps: float = 3.0
    size_px: int = 256
    camera_height_m: float = 1.0
    camera_pitch_deg: float = 0.0
    sway: bool = True
    stereo: bool = False
    depth: bool = False
    video: str = "mp4"
    walker_mode: str = "wearer"
    building: BuildingSettings | None = None
    walker: WalkerSettings = field(default_factory=WalkerSettings)
    wearer: WearerSettings = field(default_factory=WearerSettings)
    truth: TruthSettings = field(default_factory=TruthSettings)
    render: RenderSettings = field(default_factory=RenderSettings)

    def __post_init__(self) -> None:
        if self.walker_mode not in WALKERS:
            raise ValueError(f"walker_mode must be one of {WALKERS}, got {self.walker_mode!r}")

    def building_settings(self) -> BuildingSettings:
        if self.building is not None:
            return self.building
        return WEARER_BUILDING if self.walker_mode == "wearer" else BuildingSettings()

    def track(self, building: Building, seed: int) -> WalkerTrack:
        """The walker's track through ``building``."""
        if self.walker_mode == "wearer":
            return simulate_wearer(building, self.seconds, seed, self.wearer)
        return simulate_walker(building, self.seconds, seed, self.walker)


@dataclass
class SimFrame:
    """One rendered frame with everything the walk writer records for it."""

    index: int
    t_s: float
    image_bgr: np.ndarray  # uint8 (S, S, 3), or (S, 2S, 3) for stereo (left | right)
    depth_m: np.ndarray | None  # float32 (S, S) or None
    speed_mps: float
    yaw_rate_rps: float
    truth: TruthRow
    pose: CameraPose


def camera_poses(track: WalkerTrack, i: int, height_m: float, sway: bool, phase_rad: float) -> CameraPose:
    """The lens pose at track index ``i``: the walker's pose plus a gait's bob, sway and wobble.

    The belt camera bobs twice per stride cycle and sways sideways once, more when walking faster.
    """
    x, y, yaw, v = track.x_m[i], track.y_m[i], track.yaw_rad[i], track.speed_mps[i]
    if not sway:
        return CameraPose(float(x), float(y), height_m, float(yaw))
    amount = min(v / 1.2, 1.2)
    bob = 0.015 * amount * math.cos(2 * phase_rad)
    side = 0.012 * amount * math.sin(phase_rad)
    wobble = math.radians(1.2) * amount * math.sin(phase_rad + 0.6)
    return CameraPose(float(x - side * math.sin(yaw)), float(y + side * math.cos(yaw)), height_m + bob,
                      float(yaw + wobble))


def _stride_phase(track: WalkerTrack) -> np.ndarray:
    """Gait phase (T,): about 0.9 stride cycles per second at 1 m/s, none when standing."""
    dt = np.diff(track.t_s, prepend=track.t_s[0])
    rate = 2 * math.pi * 0.9 * np.sqrt(np.maximum(track.speed_mps, 0.0))
    return np.cumsum(rate * dt)


def render_walk(seed: int, settings: SimSettings = SimSettings(), building: Building | None = None,
                walk_seed: int | None = None) -> Iterator[SimFrame]:
    """Frames of a walk through ``building`` (default: the generated building of ``seed``).

    ``walk_seed`` draws another walk (start and route) through the same building; None: ``seed``.
    """
    building = building or generate_building(seed, settings.building_settings())
    track = settings.track(building, seed if walk_seed is None else walk_seed)
    lens = FisheyeLens(settings.size_px)
    renderer = Renderer(building, lens, settings.camera_pitch_deg, settings.render, seed=seed)
    truth = GroundTruth(building, settings.truth)
    phase = _stride_phase(track)
    n_frames = max(1, int(math.floor(settings.seconds * settings.fps + 1e-9)))
    for k in range(n_frames):
        t_s = k / settings.fps
        i = track.at(t_s)
        pose = camera_poses(track, i, settings.camera_height_m, settings.sway, float(phase[i]))
        if settings.stereo:
            half = STEREO_BASELINE_M / 2
        views = []
        for offset in ((half, -half) if settings.stereo else (0.0,)):
            shifted = CameraPose(pose.x_m - offset * math.sin(pose.yaw_rad), pose.y_m + offset * math.cos(pose.yaw_rad),
                                 pose.height_m, pose.yaw_rad)
            views.append(renderer.render(shifted, with_depth=settings.depth and not settings.stereo))
        image = np.hstack([v[0] for v in views]) if settings.stereo else views[0][0]
        yield SimFrame(k, t_s, image, views[0][1], float(track.speed_mps[i]), float(track.yaw_rate_rps[i]),
                       truth.at(float(track.x_m[i]), float(track.y_m[i]), float(track.yaw_rad[i])), pose)


def walk_meta(seed: int, settings: SimSettings, building_name: str) -> WalkMeta:
    """The walk.yaml of a simulated walk."""
    s = settings.size_px
    return WalkMeta(
        fps=settings.fps, width_px=2 * s if settings.stereo else s, height_px=s,
        layout="stereo-sbs" if settings.stereo else "mono",
        camera=CameraModel(model="equidistant", fov_deg=180.0, cx_px=s / 2, cy_px=s / 2, radius_px=s / 2),
        camera_height_m=settings.camera_height_m, source=f"simulator seed {seed}, {settings.walker_mode} walker",
        building=building_name,
    )


def simulate_walk(out_dir: str | Path, seed: int, settings: SimSettings = SimSettings(),
                  progress: Callable[[int, int], None] | None = None, walk_seed: int | None = None) -> Path:
    """Simulate one walk and write it to ``out_dir`` (which must not exist or be empty).

    Returns the walk folder. ``progress(done, total)`` is called after each frame. ``walk_seed``:
    another walk through the building of ``seed`` (e.g. a guided walk for ``walkaid adapt``).
    """
    if settings.stereo and settings.depth:
        raise ValueError("depth is for mono walks (the RGB-D baseline)")
    building = generate_building(seed, settings.building_settings())
    total = max(1, int(math.floor(settings.seconds * settings.fps + 1e-9)))
    with WalkWriter(out_dir, walk_meta(seed, settings, building.name), video=settings.video) as writer:
        for frame in render_walk(seed, settings, building, walk_seed):
            writer.add(frame.image_bgr, t_s=frame.t_s, speed_mps=frame.speed_mps, yaw_rate_rps=frame.yaw_rate_rps,
                       truth=frame.truth, depth=None if frame.depth_m is None else frame.depth_m.astype(np.float16))
            if progress:
                progress(frame.index + 1, total)
    return Path(out_dir)


def cached_walk(path: str | Path, seed: int, settings: SimSettings = SimSettings(),
                progress: Callable[[int, int], None] | None = None, walk_seed: int | None = None) -> Path:
    """The simulated walk at ``path`` (a cache entry), simulated there first if it is not there yet.

    The walk is written to a hidden folder beside ``path`` and moved into place only when
    complete, so a stopped simulation leaves no half walk behind; when another process finishes
    the same walk first, its copy is kept. Arguments as :func:`simulate_walk`.
    """
    path = Path(path)
    if (path / META_FILE).exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_work(path)
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.name}-") as tmp:
        simulate_walk(Path(tmp) / "walk", seed, settings, progress, walk_seed)
        try:
            (Path(tmp) / "walk").replace(path)
        except OSError:  # another process finished the same walk first
            if not (path / META_FILE).exists():
                raise
    return path


STALE_WORK_S = 6 * 3600  # a hidden work folder untouched this long was left by a process killed outright


def _remove_stale_work(path: Path) -> None:
    """Remove the hidden work folders of ``path`` that a killed simulation left (SIGKILL skips the clean-up);
    a folder written to in the last :data:`STALE_WORK_S` may be another process's, simulating now, and is kept."""
    for work in path.parent.glob(f".{path.name}-*"):
        try:
            idle_s = time.time() - _last_written(work)
        except OSError:  # gone meanwhile: its process finished
            continue
        if idle_s > STALE_WORK_S:
            log.info("removing %s, left by a simulation that was killed", work)
            shutil.rmtree(work, ignore_errors=True)


def _last_written(work: Path) -> float:
    """When anything in a work folder was last written (its walk's files are written as frames come)."""
    walk = work / "walk"
    entries = list(os.scandir(walk)) if walk.is_dir() else []
    return max([work.stat().st_mtime, *(e.stat().st_mtime for e in entries)])


def benchmark(size_px: int = 256, frames: int = 120, seed: int = 0, with_depth: bool = False) -> dict:
    """Rendering speed on this machine (one thread): frames per second, mono, at ``size_px``.

    Renders ``frames`` frames walking down a generated building's main corridor (the setup,
    texture baking and the walker are not timed).
    """
    building = generate_building(seed)
    renderer = Renderer(building, FisheyeLens(size_px), 0.0, seed=seed)
    poses = [CameraPose(1.2 + 0.1 * k % 20.0, 0.05 * math.sin(k / 5), 1.0, 0.3 * math.sin(k / 17)) for k in range(frames)]
    renderer.render(poses[0], with_depth)  # warm up
    start, start_cpu = time.perf_counter(), time.process_time()
    for pose in poses:
        renderer.render(pose, with_depth)
    elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    # CPU time is what one core spends; wall clock also counts waiting for a shared core.
    return {"size_px": size_px, "frames": frames, "seconds": elapsed, "fps": frames / elapsed,
            "cpu_seconds": cpu, "fps_cpu": frames / cpu, "ms_per_frame_cpu": 1000 * cpu / frames,
            "depth": with_depth}


__all__ = ["SimSettings", "SimFrame", "simulate_walk", "cached_walk", "render_walk", "benchmark", "walk_meta",
           "straight_corridor", "generate_building"]
