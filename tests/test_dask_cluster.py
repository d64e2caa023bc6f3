"""`sitemap plan-batch --scheduler` on a real dask.distributed cluster: a `dask scheduler`
and two `dask worker` processes (the real CLI, separate OS processes, 127.0.0.1 only),
one worker killed mid-site, then the same site's retry killed too.

The truth: which tasks this test killed (seen on the scheduler the moment before), so
which site must succeed on its retry and which must be reported failed; every site
reported exactly once; successful sites' plans are identical to each other (the same
site.tif), cover the dig area, and came back to the caller (their provenance names the
sha256, computed here, of the site.tif given).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pyproj import Transformer
from shapely.geometry import Polygon

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
SITES = ("s1", "s2", "s3", "s4")


@pytest.fixture(scope="module")
def site_tif(tmp_path_factory) -> Path:
    from bench.scaling import make_site  # 60 x 40 m at 0.2 m, the layers test design

    return make_site(tmp_path_factory.mktemp("cluster")) / "site.tif"


@pytest.fixture()
def cluster(tmp_path: Path):
    """A scheduler and two nanny-managed workers on 127.0.0.1; always torn down."""
    from distributed import Client

    from bench.dask_processes import DASK, dask_processes

    if not DASK.exists():
        pytest.skip("the dask command is not installed beside this python")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
        # The command retries a dead worker's site once itself; the scheduler must not
        # retry as well, and hands each worker one task at a time.
        "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
        "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0",
    }
    with dask_processes(2, env, log_dir=tmp_path, worker_args=("--death-timeout", "60")) as address, Client(address, timeout=60) as client:
        yield address, client, env


def _wait_for_task(client, want, deadline: float, cli: subprocess.Popen) -> tuple[str, str]:
    """(worker address, task key) of the first processing task for which ``want(key, keys of its worker)``."""
    while time.monotonic() < deadline:
        for addr, keys in client.processing().items():
            keys = [str(k) for k in keys]
            for k in keys:
                if want(k, keys):
                    return addr, k
        assert cli.poll() is None, "the batch ended before the task to kill was seen"
        time.sleep(0.05)
    raise AssertionError("timed out waiting for a task to kill")


def _kill_worker(client, addr: str, deadline: float) -> set[str]:
    """SIGKILL the worker at ``addr``; the tasks it held the moment before."""
    pid = client.run(os.getpid, workers=[addr])[addr]
    held = {str(k) for k in client.processing(workers=[addr]).get(addr, ())}
    os.kill(pid, signal.SIGKILL)  # like the kernel's OOM killer: no clean-up
    # Until the scheduler has noticed, it still lists the dead worker's tasks as processing.
    while addr in client.scheduler_info()["workers"]:
        assert time.monotonic() < deadline, "the scheduler did not notice the killed worker"
        time.sleep(0.05)
    return held


def test_batch_on_a_cluster_survives_killed_workers(cluster, site_tif: Path, tmp_path: Path) -> None:
    address, client, env = cluster
    sites = tmp_path / "sites.yaml"
    sites.write_text("sites:\n" + "".join(f"  - {{name: {s}, site: {site_tif.parent}}}\n" for s in SITES))
    out = tmp_path / "out"
    cli = subprocess.Popen(
        [sys.executable, "-m", "pipelines.cli", "plan-batch", str(sites), "--out", str(out), "--scheduler", address],
        env=env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        killed: set[str] = set()  # task keys held by a worker when it was killed

        def site_of(key: str) -> str:
            return key.split("-")[2]  # plan-batch-NAME-RUN-ATTEMPT

        # 1. Kill the worker running the first site seen: it must succeed on its retry.
        addr, key = _wait_for_task(client, lambda k, _: k.startswith("plan-batch-") and k.endswith("-1"), deadline, cli)
        once = site_of(key)
        killed |= _kill_worker(client, addr, deadline)
        # 2. Kill the worker of another site's first attempt, then of its retry: it must fail.
        addr, key = _wait_for_task(client, lambda k, held: k.endswith("-1") and site_of(k) != once and not any(site_of(h) == once for h in held), deadline, cli)
        twice = site_of(key)
        killed |= _kill_worker(client, addr, deadline)
        addr, key = _wait_for_task(client, lambda k, _: k.startswith(f"plan-batch-{twice}-") and k.endswith("-2"), deadline, cli)
        killed |= _kill_worker(client, addr, deadline)
        stdout, stderr = cli.communicate(timeout=max(10.0, deadline - time.monotonic()))
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    # A site fails when both its tasks died with their workers, else succeeds on the next.
    deaths = {x: sum(site_of(k) == x for k in killed) for x in SITES}
    assert deaths[once] == 1 and deaths[twice] == 2
    summary = json.loads((out / "summary.json").read_text())
    rows = {r["site"]: r for r in summary["per_site"]}
    assert sorted(r["site"] for r in summary["per_site"]) == sorted(SITES)  # each once
    failed = {x for x in SITES if deaths[x] >= 2}
    assert cli.returncode == (1 if failed else 0), stderr
    assert summary["failed"] == len(failed) and summary["succeeded"] == len(SITES) - len(failed)
    for x in SITES:
        assert rows[x]["success"] == (x not in failed), rows[x]
        assert rows[x]["attempts"] == min(deaths[x] + 1, 2), rows[x]
        if x in failed:
            assert "worker died" in rows[x]["error"]
    csv_sites = [line.split(",")[0] for line in (out / "summary.csv").read_text().splitlines()[1:]]
    assert sorted(csv_sites) == sorted(SITES)

    sha = hashlib.sha256(site_tif.read_bytes()).hexdigest()
    plans = {}
    for s in SITES:
        if s in failed:
            continue
        plan = json.loads((out / s / "plan" / "plan.json").read_text())
        assert plan["provenance"]["inputs"]["site"]["sha256"] == sha
        assert plan["metrics"]["coverage"] >= 0.99
        assert rows[s]["poses"] == len(plan["base_poses"])
        plans[s] = [(p["x_m"], p["y_m"], p["yaw_rad"]) for p in plan["base_poses"]]
    first = next(iter(plans.values()))
    assert all(v == first for v in plans.values())  # the retried site's plan is the same plan


def test_bench_on_a_cluster_matches_local(cluster, tmp_path: Path) -> None:
    """`sitemap bench --scheduler` plans on the cluster's workers: the same per-site results
    as planning in this process (the planner is deterministic)."""
    from shapely.geometry import box, mapping

    address, client, env = cluster
    to_ll = Transformer.from_crs(32632, 4326, always_xy=True)
    feats = []
    for x, side in ((0.0, 24.0), (200.0, 32.0), (400.0, 18.0)):  # square building pits in Zürich
        sq = box(465000.0 + x, 5247000.0, 465000.0 + x + side, 5247000.0 + side)
        lon, lat = to_ll.transform(*np.asarray(sq.exterior.coords).T)
        feats.append({"type": "Feature", "properties": {}, "geometry": mapping(Polygon(np.c_[lon, lat]))})
    fp = tmp_path / "three.geojson"
    fp.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    runs = {}
    for label, extra in (("cluster", ["--scheduler", address]), ("local", ["--workers", "1"])):
        out = tmp_path / f"{label}.json"
        r = subprocess.run(
            [sys.executable, "-m", "pipelines.cli", "bench", str(fp), "--dataset", "foundations", "--no-compare", "--out", str(out), "--quiet", *extra],
            env=env,
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert r.returncode == 0, r.stderr
        runs[label] = {s["id"]: s for s in json.loads(out.read_text())["per_site"]}
    assert sorted(runs["cluster"]) == sorted(runs["local"]) and len(runs["local"]) == 3
    for sid, row in runs["local"].items():
        other = runs["cluster"][sid]
        assert other["success"] == row["success"] and other.get("n_poses") == row.get("n_poses")
        assert other.get("coverage") == pytest.approx(row.get("coverage"))
