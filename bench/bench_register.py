"""Benchmark `sitemap register` against bare KISS-ICP, side by side in one run.

    python -m bench.bench_register            # default size (a few minutes)
    python -m bench.bench_register --full     # + the 1,000-sweep x 64k-point memory case

1. Throughput: the same generated 10 Hz sweeps through (a) the bare KISS-ICP loop
   (``KissICP.register_frame`` on every sweep, nothing else), (b) our odometry loop
   alone (``sitemap.registration.odometry.Odometry``, no GPS) and (c) the whole
   ``sitemap register`` command (odometry, graph, loops, second mapping pass, outlier
   removal, writing map.laz). Each runs in its own subprocess, so peak RSS is its own
   (``resource.getrusage``). All stream the sweeps from the same survey directory.
   Order A B C C B A, the faster run of each kept (the machine's load drifts).
   Goal: register >= 0.8 x KISS-ICP sweeps/s.
2. Robust loss: absolute trajectory error on the faulty-GPS survey (GpsFaults.paper())
   (one loop, sweeps 1 s apart) with the Huber loss and outlier rejection on and
   off -- one odometry pass, the graph solved four ways.
3. --full: 1,000 sweeps of ~64k points; goal: register's peak RSS <= 2 GB.

Writes bench/results/register.json (and, with --full, register_full.json) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "register.json"
RESULTS_FULL = RESULTS.with_name("register_full.json")  # kept when a later run has no --full
RESULTS_ABLATION = RESULTS.with_name("register_ablation.json")


# -- workers (run in a subprocess: python -m bench.bench_register --worker KIND DIR) --------
def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _worker_kiss(survey_dir: str) -> dict:
    from kiss_icp.kiss_icp import KissICP

    from sitemap.io import open_survey
    from sitemap.registration.config import OdometryConfig
    from sitemap.registration.odometry import kiss_config

    t0, c0 = time.perf_counter(), _cpu_s()
    s = open_survey(survey_dir)
    kiss = KissICP(kiss_config(OdometryConfig(), s.config.min_range_m, s.config.max_range_m))
    n = pts = 0
    for sw in s.sweeps():
        kiss.register_frame(sw.points, sw.times if sw.times is not None else np.empty(0))
        n += 1
        pts += len(sw.points)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    return {"sweeps": n, "points_per_sweep": pts / max(n, 1), "wall_s": wall, "cpu_s": cpu, "sweeps_per_s": n / wall, "peak_rss_mb": _peak_rss_mb()}


def _worker_odometry(survey_dir: str) -> dict:
    from sitemap.io import open_survey
    from sitemap.registration.config import OdometryConfig
    from sitemap.registration.odometry import Odometry

    t0, c0 = time.perf_counter(), _cpu_s()
    s = open_survey(survey_dir)
    odo = Odometry(OdometryConfig(), s.config.min_range_m, s.config.max_range_m)
    n = 0
    for sw in s.sweeps():
        odo.register(sw)
        n += 1
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    return {"sweeps": n, "wall_s": wall, "cpu_s": cpu, "sweeps_per_s": n / wall, "peak_rss_mb": _peak_rss_mb()}


def _worker_register(survey_dir: str) -> dict:
    from pipelines.cli import app

    with tempfile.TemporaryDirectory(prefix="bench-register-site-") as site:
        t0, c0 = time.perf_counter(), _cpu_s()
        app(["register", survey_dir, "--site", site, "--quiet"], standalone_mode=False)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
        report = json.loads((Path(site) / "register_report.json").read_text())
        laz_mb = (Path(site) / "map.laz").stat().st_size / 1e6
    n = report["sweeps"]["total"]
    return {
        "sweeps": n,
        "wall_s": wall,
        "cpu_s": cpu,
        "sweeps_per_s": n / wall,
        "peak_rss_mb": _peak_rss_mb(),
        "timings_s": report["timings_s"],
        "map_points": report["map"]["points"],
        "map_laz_mb": laz_mb,
    }


def _spawn(kind: str, survey_dir: Path) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", "bench.bench_register", "--worker", kind, str(survey_dir)],
        capture_output=True,
        text=True,
        check=False,
        cwd=Path(__file__).resolve().parents[1],
    )
    if out.returncode != 0:
        raise RuntimeError(f"{kind} worker failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# -- cases ----------------------------------------------------------------------------------
def _make(dir_: Path, **kw) -> object:
    from sitemap.synth import SynthConfig, make_survey

    if (dir_ / "truth" / "world.json").exists():
        from sitemap.synth import load_truth

        return load_truth(dir_)
    return make_survey(dir_, SynthConfig(design_kml=False, **kw))


def throughput(work: Path, sweeps: int, columns: int, beams: int, period: float = 0.1, repeat: bool = True, decimated: bool = False, goal: float = 0.9) -> dict:
    """A 10 Hz survey (every sweep, as recorded): KISS-ICP's own setting; ``decimated``: sweeps
    ``period`` apart with the paper's GPS faults, the odometry-only run left out."""
    from sitemap.synth import GpsFaults

    d = work / (f"throughput_{sweeps}x{beams}x{columns}" + ("" if period == 0.1 else f"_{period:g}s"))
    duration = (sweeps - 1) * period
    # The paper's faults need 60 s; a shorter survey gets a 3 s outage and two outliers.
    faults = GpsFaults.paper(duration) if duration >= 60.0 else GpsFaults(outage=(round(0.4 * duration, 1), 3.0), outliers=(2, 2.0, 8.0))
    extra = {"faults": faults, "seed": 5} if decimated else {}
    _make(d, duration_s=duration, sweep_period_s=period, columns=columns, beams=beams, **extra)
    # A shared machine's load drifts: run A B C C B A and keep each one's faster run.
    runs: dict[str, list[dict]] = {"kiss": [], "odometry": [], "register": []}
    if decimated:
        order: tuple[str, ...] = ("kiss", "register", "register", "kiss")
    else:
        order = ("kiss", "odometry", "register", "register", "odometry", "kiss") if repeat else ("kiss", "register")
    for kind in order:
        runs[kind].append(_spawn(kind, d))
    kiss, reg = (min(runs[k], key=lambda r: r["wall_s"]) for k in ("kiss", "register"))
    odo = min(runs["odometry"], key=lambda r: r["wall_s"]) if runs["odometry"] else None
    for r, k in ((kiss, "kiss"), (odo, "odometry"), (reg, "register")):
        if r is not None:
            r["wall_s_runs"] = [round(x["wall_s"], 2) for x in runs[k]]
    return {
        "survey": {"sweeps": kiss["sweeps"], "points_per_sweep": round(kiss["points_per_sweep"]), "sweep_period_s": period, "beams": beams, "columns": columns},
        "kiss_icp": kiss,
        "odometry_only": odo,
        "register": reg,
        "ratio": reg["sweeps_per_s"] / kiss["sweeps_per_s"],
        "ratio_vs_odometry_only": reg["sweeps_per_s"] / odo["sweeps_per_s"] if odo else None,
        # CPU seconds are less sensitive than wall time to other jobs on a shared machine
        "ratio_cpu": kiss["cpu_s"] / reg["cpu_s"],
        "goal_ratio": goal,
    }


def robust_loss(work: Path) -> list[dict]:
    from sitemap.io import open_survey
    from sitemap.registration.config import RegisterConfig
    from sitemap.registration.gps import anchor_frame, measurements
    from sitemap.registration.odometry import Odometry, to_sweep_times
    from sitemap.registration.pipeline import georeference, odometry_pass
    from sitemap.synth import GpsFaults

    d = work / "faults"
    truth = _make(d, laps=1.0, sweep_period_s=1.0, columns=512, faults=GpsFaults.paper())
    s = open_survey(d)
    base = RegisterConfig()
    frame = anchor_frame(s.gps)
    meas = measurements(s.gps, frame, s.config.time_offset_s, base.gps)
    run = odometry_pass(s, Odometry(base.odometry, s.config.min_range_m, s.config.max_range_m), base, meas=meas)
    idx = np.searchsorted(truth.times, run.sweep_times)
    truth_enu = frame.pose_ecef_to_enu(truth.trajectory_ecef.poses[idx])
    rows = []
    for name, graph in (
        ("Huber + outlier rejection (default)", {}),
        ("Huber only", {"reject_outliers": False}),
        ("least squares + outlier rejection", {"robust": "none"}),
        ("least squares (--no-robust, no rejection)", {"robust": "none", "reject_outliers": False}),
    ):
        cfg = RegisterConfig.model_validate({"graph": graph})
        geo = georeference(s, run, frame, meas, cfg)
        poses = to_sweep_times(run.times, geo.poses, run.sweep_times)
        e = np.linalg.norm(poses[:, :3, 3] - truth_enu[:, :3, 3], axis=1)
        rejected = set(geo.meas.rows[~geo.active].tolist())
        rows.append(
            {
                "variant": name,
                "ate_rmse_m": float(np.sqrt(np.mean(e**2))),
                "ate_max_m": float(e.max()),
                "rejected": len(rejected),
                "true_outliers_rejected": len(rejected & set(truth.outlier_rows.tolist())),
                "loop_closures": len(geo.graph.loops),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_register", description=__doc__.split("\n\n")[0])
    ap.add_argument("--full", action="store_true", help="also the 1,000-sweep x 64k-point memory case")
    ap.add_argument("--sweeps", type=int, default=150, help="sweeps of the throughput case (default 150, 10 Hz; 0 skips it)")
    ap.add_argument("--workdir", type=Path, default=None, help="keep generated surveys here (default: a temp dir)")
    ap.add_argument(
        "--decimated-sweeps", type=int, default=50, help="sweeps of the decimated throughput case (1.2 s apart, GPS faults; default 50; 0 skips it)"
    )
    ap.add_argument("--throughput-only", action="store_true", help="only the two side-by-side throughput cases")
    ap.add_argument("--ablation", action="store_true", help="only the ablation of error sources (bench/register_ablation.py)")
    ap.add_argument("--surveys", nargs="*", default=None, help="with --ablation: only these surveys (decimated, 10hz)")
    ap.add_argument("--variants", nargs="*", default=None, help="with --ablation: only the variants whose names contain one of these")
    ap.add_argument("--worker", nargs=2, metavar=("KIND", "DIR"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        kind, d = args.worker
        res = {"kiss": _worker_kiss, "odometry": _worker_odometry, "register": _worker_register}[kind](d)
        print(json.dumps(res))
        return 0

    work = args.workdir or Path(tempfile.mkdtemp(prefix="bench-register-"))
    work.mkdir(parents=True, exist_ok=True)
    if args.ablation:
        return _ablation(work, args.surveys, args.variants)
    t0 = time.perf_counter()
    result: dict = {"area": "register", "cpus": os.cpu_count(), "load_avg_at_start": os.getloadavg()[0]}
    result["throughput"] = throughput(work, args.sweeps, columns=768, beams=128) if args.sweeps else None
    result["throughput_decimated"] = (
        throughput(work, args.decimated_sweeps, columns=512, beams=128, period=1.2, decimated=True, goal=1.2) if args.decimated_sweeps else None
    )
    result["robust_loss"] = robust_loss(work) if not args.throughput_only else []
    result["full"] = throughput(work, 1000, columns=1536, beams=128, repeat=False) if args.full else None
    result["bench_wall_s"] = time.perf_counter() - t0
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    outputs = [(RESULTS, result)]
    if args.full:
        outputs.append((RESULTS_FULL, {k: result[k] for k in ("area", "cpus", "load_avg_at_start", "full")}))
    for path, data in outputs:
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(data, indent=2) + "\n")
        os.replace(tmp, path)
    _print(result)
    return 0


def _ablation(work: Path, only: list[str] | None, variant_filter: list[str] | None = None) -> int:
    from bench.register_ablation import ablation

    t0 = time.perf_counter()
    result = {"area": "register_ablation", "cpus": os.cpu_count(), "load_avg_at_start": os.getloadavg()[0]}
    print(f"{'':2} {'survey':<10} {'variant':<52}")
    result["rows"] = ablation(work, only, log=lambda line: print(line, flush=True), variant_filter=variant_filter)
    result["bench_wall_s"] = time.perf_counter() - t0
    path = RESULTS_ABLATION if not only else RESULTS_ABLATION.with_name(f"register_ablation_{'_'.join(only)}.json")
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp, path)
    print(f"(wall {result['bench_wall_s']:.0f} s, load average at start {result['load_avg_at_start']:.1f} on {result['cpus']} CPUs; wrote {path.name})")
    return 0


def _print(r: dict) -> None:
    def row(name: str, x: dict) -> str:
        return f"  {name:<28} {x['sweeps_per_s']:>9.2f} {x['wall_s']:>9.1f} {x['cpu_s']:>9.1f} {x['peak_rss_mb']:>12.0f}"

    for key, title in (("throughput", "throughput"), ("throughput_decimated", "throughput, decimated survey"), ("full", "memory case (--full)")):
        t = r.get(key)
        if not t:
            continue
        sv = t["survey"]
        print(f"{title}: {sv['sweeps']} sweeps of {sv['points_per_sweep']} points ({sv['beams']} x {sv['columns']}, every {sv['sweep_period_s']} s)")
        print(f"  {'':<28} {'sweeps/s':>9} {'wall s':>9} {'CPU s':>9} {'peak RSS MB':>12}")
        print(row("bare KISS-ICP", t["kiss_icp"]))
        if t["odometry_only"]:
            print(row("our odometry loop only", t["odometry_only"]))
        print(row("sitemap register (stage)", t["register"]))
        if t["odometry_only"]:
            print(
                f"  wall s of both runs: KISS-ICP {t['kiss_icp']['wall_s_runs']}, odometry {t['odometry_only']['wall_s_runs']}, "
                f"register {t['register']['wall_s_runs']}"
            )
        print(f"  ratio register / KISS-ICP: {t['ratio']:.2f} (goal >= {t['goal_ratio']}; by CPU time {t['ratio_cpu']:.2f})")
        if t["ratio_vs_odometry_only"]:
            print(f"  ratio register / odometry only: {t['ratio_vs_odometry_only']:.2f}")
        print(f"  register steps (s): {', '.join(f'{k} {v:.1f}' for k, v in t['register']['timings_s'].items())}")
        if key == "full":
            print(f"  register peak RSS {t['register']['peak_rss_mb']:.0f} MB (goal <= 2048 MB), map {t['register']['map_points']} points")
    print("robust loss on the faulty-GPS survey (GpsFaults.paper()):")
    print(f"  {'variant':<44} {'ATE RMSE m':>10} {'ATE max m':>10} {'rejected':>9} {'of 5 true':>9}")
    for x in r["robust_loss"]:
        print(f"  {x['variant']:<44} {x['ate_rmse_m']:>10.3f} {x['ate_max_m']:>10.3f} {x['rejected']:>9} {x['true_outliers_rejected']:>9}")
    print(f"(bench wall time {r['bench_wall_s']:.0f} s; load average at start {r['load_avg_at_start']:.1f} on {r['cpus']} CPUs)")


if __name__ == "__main__":
    raise SystemExit(main())
