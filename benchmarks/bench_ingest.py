"""Benchmark of ``underhand ingest``'s frame pipeline: speed, synthetic accuracy, real photos.

Run::

    .venv/bin/python benchmarks/bench_ingest.py            # all three sections
    .venv/bin/python benchmarks/bench_ingest.py --frames 600 --markdown

Every section runs each detector configuration of ``CONFIGS``: the AprilTag 3 C library
(``--detector apriltag``, the default; and, for comparison, with ``decimate=2`` and with a
0.8 px ``blur`` of the quad search image) and OpenCV's
aruco (``--detector opencv``) with each of its corner refinements.

1. **Speed.** ``--frames`` synthetic 640×480 frames with one 36h11 tag (f = 500 px, a
   25 mm tag at 0.16-0.22 m, random tilt), written as PNG files and as an MJPG video into
   a temporary folder, then run through :func:`underhand_cli.ingest.detect_frames` (decode,
   detect, refine, pose) with 1 and 2 worker threads; and the five real 640×480 photos of
   ``tests/data/apriltag-photos``, each detected ``--photo-repeats`` times (detection only).
   Goal: >= 100 frames/s at 640×480.
2. **Synthetic accuracy** at the default render (1280×720, f = 900 px, 25 mm tag at about
   0.25 m near :data:`~underhand_cli.ingest.render.DEFAULT_T_PALM_CAMERA`): median and 95th
   percentile position (mm) and rotation (rad) error against the truth, per corner
   refinement. Goal: median <= 0.5 mm and <= 0.01 rad.
3. **Real photos** in ``tests/data/apriltag-photos`` (the same files as
   ``shared/data/apriltag-photos``; ``--photos DIR`` reads another copy): recall (tags found
   of the tags in each photo set) and mean corner distance from the C library's own corners
   (full resolution, edge refinement) per set; yaw error on the Duckietown rotation set
   (goal <= 4° on every image) and the AprilTags.jl centres (goal <= 0.5 px).
4. **End to end** (``--only end-to-end``, not in the default run: it takes minutes), over
   ``--seeds`` seeds: ``underhand simulate --hand model_o --noise paper --seed S --steps
   --e2e-steps --render DIR``, the session's motor commands as a motor CSV, ``underhand ingest
   frames DIR --calib DIR/camera.yaml --tag-size 0.025 --tag-id 0 --camera-in-palm
   DIR/camera_in_palm.yaml --motors motors.csv -o ingested.mcap``, then ``underhand estimate
   ingested.mcap --hand model_o --particles --e2e-particles --seed 0``. Reported per seed:
   the ingested poses' error against ``/truth/pom``, and the estimate's max joint error
   against the final ``/truth/config`` of the simulated log (the ingested log has no truth;
   the error is computed as ``estimate`` computes ``max_joint_error_rad``: refined
   configuration if there is one). For reference, ``estimate`` on the simulated log itself
   (its noisy ``paper`` poses). Goal: median max joint error <= 0.06 rad.

Prints plain tables (``--markdown``: Markdown tables for ``docs/results.md``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from underhand_cli.ingest import (
    DEFAULT_T_PALM_CAMERA,
    CameraIntrinsics,
    CornerRefinement,
    DetectorKind,
    DetectorParams,
    RenderSettings,
    TagDetector,
    TagPoseEstimator,
    default_intrinsics,
    detect_frames,
    open_frames,
    render_frame,
    tag_in_camera,
)
from underhand_cli.se3 import Pose, geodesic_angle, matrix_from_rotvec

PHOTOS = ROOT / "tests" / "data" / "apriltag-photos"
OPENCV = DetectorKind.OPENCV
CONFIGS: list[tuple[str, DetectorParams]] = [
    ("apriltag (default)", DetectorParams()),
    ("apriltag, decimate 2", DetectorParams(decimate=2.0)),
    ("apriltag, blur 0.8 px", DetectorParams(blur=0.8)),
    ("opencv, edges", DetectorParams(detector=OPENCV)),
    ("opencv, CORNER_REFINE_APRILTAG", DetectorParams(detector=OPENCV, refinement="apriltag")),  # type: ignore[arg-type]
    ("opencv, none", DetectorParams(detector=OPENCV, refinement=CornerRefinement.NONE)),
]
#: Every tag in each photo set (the C library finds exactly these; checked on the images).
PHOTO_SETS: dict[str, dict[str, list[int]]] = {
    "Duckietown 640x480 (4 photos)": {
        "duckietown/test_image.png": [60, 82, 318, 328, 387],
        "duckietown/test_image_multiple_01.png": [22, 24, 58, 85, 144, 198],
        "duckietown/test_image_multiple_05.png": [22, 24, 85, 198],
        "duckietown/test_image_multiple_10.png": [24, 58, 85, 198],
    },
    "Duckietown rotation 1056x792 (7 photos)": {
        f"duckietown/test_image_rotation_{d}.png": [76] for d in (-60, -40, -20, 0, 20, 40, 60)
    },
    "AprilTags.jl 640x480 (1 photo)": {"apriltags-jl/tagtest.jpg": [5, 6, 9]},
}
DUCKIETOWN_K = [329.8729619143081, 0.0, 528.0, 0.0, 332.94611303946357, 396.0, 0.0, 0.0, 1.0]
JL_REFERENCE_ROW_COL = {5: (404.5, 176.1), 6: (134.0, 216.1), 9: (412.0, 130.1)}


def _table(title: str, header: list[str], rows: list[list[str]], markdown: bool) -> None:
    print()
    if markdown:
        print(f"#### {title}\n")
        print("| " + " | ".join(header) + " |")
        print("|" + "|".join("---" for _ in header) + "|")
        for row in rows:
            print("| " + " | ".join(row) + " |")
        return
    print(title)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)))


def _speed_frames(folder: Path, n: int, rng: np.random.Generator) -> None:
    import cv2

    camera = CameraIntrinsics.pinhole(500.0, 640, 480)
    video = cv2.VideoWriter(
        str(folder / "video.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480), False
    )
    images = folder / "png"
    images.mkdir()
    for i in range(n):
        R = matrix_from_rotvec(rng.uniform(-0.4, 0.4, 3))
        t = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), rng.uniform(0.16, 0.22)])
        T = Pose(R, t)
        image = render_frame(
            T, camera, rng, RenderSettings(tag_id=i % 20, background=float(rng.uniform(60, 160)))
        )
        cv2.imwrite(str(images / f"frame_{i:06d}.png"), image)
        video.write(image)
    video.release()


def bench_speed(n_frames: int, repeats: int, photos: Path, markdown: bool) -> None:
    import cv2

    rng = np.random.default_rng(11)
    camera = CameraIntrinsics.pinhole(500.0, 640, 480)
    estimator = TagPoseEstimator(camera, 0.025)
    rows = []
    real = [
        cv2.imread(str(photos / f), cv2.IMREAD_GRAYSCALE)
        for group in PHOTO_SETS.values()
        for f in group
    ]
    real = [g for g in real if g is not None and g.shape == (480, 640)]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        _speed_frames(folder, n_frames, rng)
        for name, params in CONFIGS:
            for label, path in (
                ("PNG folder", folder / "png"),
                ("MJPG video", folder / "video.avi"),
            ):
                for workers in (1, 2):
                    source = open_frames(path, fps=30.0)
                    start = time.perf_counter()
                    found = sum(
                        bool(r.detections)
                        for r in detect_frames(source, estimator, params, workers=workers)
                    )
                    elapsed = time.perf_counter() - start
                    rows.append(
                        [
                            name,
                            label,
                            str(workers),
                            f"{found}/{n_frames}",
                            f"{n_frames / elapsed:.0f}",
                        ]
                    )
            if real:
                detector = TagDetector(params)
                start = time.perf_counter()
                tags = sum(len(detector.detect(g)) for _ in range(repeats) for g in real)
                elapsed = time.perf_counter() - start
                n = repeats * len(real)
                rows.append(
                    [name, f"{len(real)} real photos, detect only", "1", f"{tags // repeats} tags",
                     f"{n / elapsed:.0f}"]
                )  # fmt: skip
                # The frame pipeline's search for one wanted tag: each photo's lowest id
                # (coarse first, then full resolution if it is missing; see detect_tag).
                wanted = [min((d.tag_id for d in detector.detect(g)), default=None) for g in real]
                start = time.perf_counter()
                hits = sum(
                    any(d.tag_id == w for d in detector.detect_tag(g, w))
                    for _ in range(repeats)
                    for g, w in zip(real, wanted, strict=True)
                )
                elapsed = time.perf_counter() - start
                rows.append(
                    [name, f"{len(real)} real photos, the lowest id wanted", "1",
                     f"{hits // repeats}/{len(real)}", f"{n / elapsed:.0f}"]
                )  # fmt: skip
    _table(
        "Speed: 640x480 frames; renders with one tag36h11: decode + detect + refine + pose",
        ["detector", "input", "workers", "found", "frames/s"],
        rows,
        markdown,
    )


def _true_corners(truth: Pose, K: np.ndarray, size_m: float) -> np.ndarray:
    """The rendered tag's corners p0..p3 in the C library's pixels, ``(4, 2)``."""
    h = size_m / 2
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    cam = obj @ truth.R.T + truth.t
    uv = cam @ K.T
    return uv[:, :2] / uv[:, 2:] + 0.5


def bench_synthetic(n: int, markdown: bool) -> None:
    intrinsics = default_intrinsics()
    K = np.asarray(intrinsics.K)
    rows = []
    for name, params in CONFIGS:
        rng = np.random.default_rng(5)
        detector = TagDetector(params)
        estimator = TagPoseEstimator(intrinsics, 0.025)
        pos, rot, corner, missed = [], [], [], 0
        for _ in range(n):
            pom = Pose(
                matrix_from_rotvec(rng.uniform(-0.3, 0.3, 3)) @ DEFAULT_T_PALM_CAMERA.R,
                np.array(
                    [rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(0.13, 0.17)]
                ),
            )
            truth = tag_in_camera(pom)
            image = render_frame(truth, intrinsics, rng)
            found = detector.detect(image)
            pose = estimator.estimate(found[0]) if found else None
            if pose is None:
                missed += 1
                continue
            pos.append(1000 * float(np.linalg.norm(pose.T_camera_tag.t - truth.t)))
            rot.append(float(geodesic_angle(pose.T_camera_tag.R, truth.R)))
            error = np.linalg.norm(found[0].corners_px - _true_corners(truth, K, 0.025), axis=1)
            corner.append(float(error.mean()))
        rows.append(
            [
                name,
                f"{n - missed}/{n}",
                f"{np.median(corner):.3f}",
                f"{np.percentile(corner, 95):.3f}",
                f"{np.median(pos):.3f}",
                f"{np.percentile(pos, 95):.3f}",
                f"{np.median(rot):.4f}",
                f"{np.percentile(rot, 95):.4f}",
            ]
        )
    _table(
        "Synthetic accuracy: 1280x720, f = 900 px, 25 mm tag at ~0.25 m, blur 0.7 px, noise 2",
        [
            "detector",
            "found",
            "corner err median px",
            "corner err p95 px",
            "pos median mm",
            "pos p95 mm",
            "rot median rad",
            "rot p95 rad",
        ],
        rows,
        markdown,
    )


def _nominal_yaw(path: Path) -> int:
    return int(re.search(r"_(-?\d+)\.png$", path.name).group(1))  # type: ignore[union-attr]


def bench_photos(photos: Path, markdown: bool) -> None:
    import cv2

    if not photos.is_dir():
        print(f"\n(real photos not found at {photos}; skipped)")
        return
    images = {
        f: cv2.imread(str(photos / f), cv2.IMREAD_GRAYSCALE) for g in PHOTO_SETS.values() for f in g
    }
    reference = TagDetector()  # the C library at full resolution with its edge refinement
    ref_corners = {
        f: {d.tag_id: d.corners_px for d in reference.detect(g)} for f, g in images.items()
    }
    recall_rows = []
    for name, params in CONFIGS:
        detector = TagDetector(params)
        row = [name]
        total_found = total = 0
        for group in PHOTO_SETS.values():
            found = 0
            errors = []
            for f, ids in group.items():
                for d in detector.detect(images[f]):
                    if d.tag_id in ids:
                        found += 1
                        if d.tag_id in ref_corners[f]:
                            errors.append(
                                np.linalg.norm(
                                    d.corners_px - ref_corners[f][d.tag_id], axis=1
                                ).mean()
                            )
            n = sum(len(ids) for ids in group.values())
            total_found += found
            total += n
            row += [f"{found}/{n}", f"{np.mean(errors):.3f}" if errors else "-"]
        row.append(f"{total_found}/{total}")
        recall_rows.append(row)
    header = ["detector"]
    for group_name in PHOTO_SETS:
        header += [f"{group_name}: found", "corner err px"]
    header.append("all: found")
    _table(
        "Real photos: tags found, and mean corner distance from the C library's corners",
        header,
        recall_rows,
        markdown,
    )
    K = np.array(DUCKIETOWN_K).reshape(3, 3)
    camera = CameraIntrinsics(K=K, dist=np.zeros(5), width=1056, height=792)
    estimator = TagPoseEstimator(camera, 0.065)
    files = sorted((photos / "duckietown").glob("test_image_rotation_*.png"), key=_nominal_yaw)
    rows = []
    for name, params in CONFIGS:
        detector = TagDetector(params)
        errors = []
        for f in files:
            found = detector.detect(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
            pose = estimator.estimate(found[0]) if found else None
            if pose is None:
                errors.append(float("nan"))
                continue
            n = pose.T_camera_tag.R[:, 2]
            errors.append(-np.degrees(np.arctan2(n[0], n[2])) - _nominal_yaw(f))
        jl = images["apriltags-jl/tagtest.jpg"]
        centres = {d.tag_id: d.center_px for d in detector.detect(jl)}
        centre_err = [
            float(np.hypot(centres[i][0] - col, centres[i][1] - row))
            if i in centres
            else float("nan")
            for i, (row, col) in JL_REFERENCE_ROW_COL.items()
        ]
        rows.append(
            [name]
            + [f"{e:+.2f}" for e in errors]
            + [f"{np.nanmean(np.abs(errors)):.2f}", f"{np.nanmax(np.abs(errors)):.2f}"]
            + [f"{sum(np.isfinite(centre_err))}/3", f"{np.nanmax(centre_err):.2f}"]
        )
    _table(
        "Real photos: Duckietown yaw error (deg) per nominal yaw; AprilTags.jl centres",
        [
            "detector",
            *[f"{_nominal_yaw(f)}°" for f in files],
            "mean abs err",
            "max abs err",
            "jl found",
            "jl max px",
        ],
        rows,
        markdown,
    )


def _cli(*args: str | Path) -> dict[str, Any]:
    """Run ``underhand ARGS --json`` in this process; its JSON summary."""
    from underhand_cli.cli import app
    from underhand_cli.cli.ingest_cmd import register

    if not any(group.name == "ingest" for group in app.registered_groups):
        register(app)  # until app.py registers the ingest sub-app
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = app([*map(str, args), "--json"], standalone_mode=False)
    if code:
        raise SystemExit(f"underhand {' '.join(map(str, args))} failed ({code}): {out.getvalue()}")
    summary: dict[str, Any] = json.loads(out.getvalue())
    return summary


def bench_end_to_end(seeds: int, steps: int, particles: int, markdown: bool) -> None:
    from underhand_cli.logio import read_log
    from underhand_cli.se3 import matrix_from_quat_xyzw

    def poses(log: Any, topic: str) -> tuple[np.ndarray, np.ndarray]:
        msgs = log.messages[topic]
        p = np.array([[m.data["pose"]["position"][k] for k in "xyz"] for m in msgs])
        q = np.array([[m.data["pose"]["orientation"][k] for k in "xyzw"] for m in msgs])
        return p, np.array([matrix_from_quat_xyzw(v) for v in q])

    rows, errors, baseline, converged = [], [], [], 0
    for seed in range(seeds):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            sim, frames, motors = folder / "sim.mcap", folder / "frames", folder / "motors.csv"
            ingested = folder / "ingested.mcap"
            _cli(
                "simulate", "--hand", "model_o", "--noise", "paper", "--seed", str(seed),
                "--steps", str(steps), "-o", sim, "--render", frames,
            )  # fmt: skip
            log = read_log(sim)
            act = log.messages["/hand/actuation"]
            motors.write_text(
                "timestamp_ns," + ",".join(act[0].data["motor_names"]) + "\n"
                + "".join(f"{m.log_time_ns}," + ",".join(map(repr, m.data["positions"])) + "\n"
                          for m in act)
            )  # fmt: skip
            start = time.perf_counter()
            ing = _cli(
                "ingest", "frames", frames, "--calib", frames / "camera.yaml", "--tag-size",
                "0.025", "--tag-id", "0", "--camera-in-palm", frames / "camera_in_palm.yaml",
                "--motors", motors, "-o", ingested,
            )  # fmt: skip
            ingest_s = time.perf_counter() - start
            p_in, R_in = poses(read_log(ingested), "/pom/pose")
            p_true, R_true = poses(log, "/truth/pom")
            pos_mm = 1000 * np.linalg.norm(p_in - p_true, axis=1)
            rot = [float(geodesic_angle(a, b)) for a, b in zip(R_in, R_true, strict=True)]
            start = time.perf_counter()
            est = _cli(
                "estimate", ingested, "--hand", "model_o", "--particles", str(particles),
                "--seed", "0",
            )  # fmt: skip
            estimate_s = time.perf_counter() - start
            truth = np.array(log.messages["/truth/config"][-1].data["positions"])
            err = float(np.max(np.abs(np.array(est["final_config"]) - truth)))
            ref = _cli("estimate", sim, "--particles", str(particles), "--seed", "0")
        errors.append(err)
        baseline.append(float(ref["max_joint_error_rad"]))
        converged += bool(est["converged"])
        rows.append(
            [
                str(seed),
                f"{ing['detections']}/{ing['frames']}",
                f"{ing['gaps']}",
                f"{np.median(pos_mm):.4f}",
                f"{np.median(rot):.5f}",
                f"{ingest_s:.1f}",
                "yes" if est["converged"] else "no",
                str(est["iterations_to_converge"] or "-"),
                f"{err:.4f}",
                f"{baseline[-1]:.4f}",
                f"{estimate_s:.0f}",
            ]
        )
    median = float(np.median(errors))
    rows.append(
        ["median", "", "", "", "", "", f"{converged}/{seeds}", "", f"{median:.4f}",
         f"{np.median(baseline):.4f}", ""]
    )  # fmt: skip
    _table(
        f"End to end: simulate --render ({steps} steps, model_o, paper noise) -> ingest frames "
        f"-> estimate ({particles} particles); goal: median max joint error <= 0.06 rad "
        f"({'met' if median <= 0.06 else 'NOT met'}: {median:.4f} rad)",
        [
            "seed", "tag found", "gaps", "pose err median mm", "rot err median rad",
            "ingest s", "converged", "iterations", "max joint err rad",
            "same, from the simulated log", "estimate s",
        ],
        rows,
        markdown,
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400, help="frames for the speed test")
    parser.add_argument("--synthetic", type=int, default=100, help="renders for the accuracy test")
    parser.add_argument("--photo-repeats", type=int, default=20, help="passes over the photos")
    parser.add_argument("--photos", type=Path, default=PHOTOS, help="the apriltag-photos folder")
    parser.add_argument("--markdown", action="store_true", help="print Markdown tables")
    parser.add_argument(
        "--only", choices=["speed", "synthetic", "photos", "end-to-end"], default=None
    )
    parser.add_argument("--seeds", type=int, default=5, help="seeds of the end-to-end test")
    parser.add_argument("--e2e-steps", type=int, default=40, help="steps of each session")
    parser.add_argument("--e2e-particles", type=int, default=10_000, help="particles")
    args = parser.parse_args()
    import os
    from importlib.metadata import version

    import cv2

    print(
        f"OpenCV {cv2.__version__}, apriltag-python {version('apriltag-python')}, "
        f"{cv2.getNumberOfCPUs()} CPUs, {cv2.getNumThreads()} OpenCV threads; "
        f"load average {', '.join(f'{v:.2f}' for v in os.getloadavg())}"
    )
    if args.only in (None, "speed"):
        bench_speed(args.frames, args.photo_repeats, args.photos, args.markdown)
    if args.only in (None, "synthetic"):
        bench_synthetic(args.synthetic, args.markdown)
    if args.only in (None, "photos"):
        bench_photos(args.photos, args.markdown)
    if args.only == "end-to-end":
        bench_end_to_end(args.seeds, args.e2e_steps, args.e2e_particles, args.markdown)


if __name__ == "__main__":
    main()
