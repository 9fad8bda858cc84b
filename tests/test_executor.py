"""Sweeps past one machine: the same jobs on the local process pool and on a Dask cluster (issue 11.4)."""

from __future__ import annotations

import numpy as np
import pytest

from hybridgen.study.sweep import DaskExecutor, LocalExecutor, make_executor, sample_plants, sweep


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    from hybridgen.codegen import generate
    from hybridgen.runtime import load
    from hybridgen.symbolic.task import load_task
    folder = str(tmp_path_factory.mktemp("exec") / "planar2_wall")
    generate(load_task("planar2_wall"), folder)
    return load(folder).folder


def _same(a, b):
    assert a.plants == b.plants
    for law in a.metrics:
        for name, values in a.metrics[law].items():
            assert np.array_equal(np.asarray(values), np.asarray(b.metrics[law][name])), (law, name)


def test_local_pool_equals_in_process(package):
    one = sweep(package, 6, duration=0.5, seed=3, workers=1)
    pool = sweep(package, 6, duration=0.5, seed=3, executor=LocalExecutor(2))
    _same(one, pool)
    assert one.summary()["vsc"]["failed"] == 0


def test_dask_local_cluster_equals_local_run(package):
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster
    local = sweep(package, 10, duration=0.5, seed=7, workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        ex = DaskExecutor(client=client, chunk=3)
        remote = sweep(package, 10, duration=0.5, seed=7, executor=ex)
        _same(local, remote)
        # run-time gains travel with the jobs
        p = {"vsc": {"phi1": 0.01, "phi2": 0.01}}
        a = sweep(package, 4, duration=0.5, seed=1, laws=("vsc",), params=p, executor=ex)
        b = sweep(package, 4, duration=0.5, seed=1, laws=("vsc",), params=p, workers=1)
        _same(a, b)
        assert not np.array_equal(a.metrics["vsc"]["chattering"],
                                  sweep(package, 4, duration=0.5, seed=1, laws=("vsc",), workers=1)
                                  .metrics["vsc"]["chattering"])
        ex.close()  # not its own client: leaves it open
        assert client.status == "running"


def test_make_executor():
    assert isinstance(make_executor(None), LocalExecutor) and make_executor("local", workers=3).workers == 3
    ex = LocalExecutor(1)
    assert make_executor(ex) is ex
    assert len(sample_plants(3, 2, 0)) == 3


def test_cli_sweep_on_dask(package, tmp_path, capsys):
    pytest.importorskip("distributed")
    from hybridgen import cli
    assert cli.main(["sweep", package, "--n", "3", "--duration", "0.3", "--executor", "dask",
                     "--out", str(tmp_path / "o")]) == 0
    assert "failed runs" in capsys.readouterr().out
    assert cli.main(["sweep", package, "--executor", "ray"]) == 2
    assert "--executor" in capsys.readouterr().err


def _square_job(job, pkg):
    """A job function for the runner test: the job squared and the package's joint count."""
    return job * job, pkg.nq


def test_one_runner_serves_sweeps_and_validation_in_order_and_stops_after_the_chunk(package):
    """hybridgen.study.jobs.Runner is the one job runner: results in the order of the jobs on 1 and 2 workers,
    progress after every chunk, and with stop the runs end after the first chunk holding an accepted result."""
    from hybridgen.study.jobs import Runner
    from hybridgen.design.validate import runner as validation_runner, run_one
    from hybridgen.runtime import load
    nq = load(package).nq
    jobs = list(range(11))
    for workers in (1, 2):
        seen = []
        with Runner(package, _square_job, workers=workers) as r:
            out = r.run(jobs, chunk=3, progress=seen.append)
            assert out == [(j * j, nq) for j in jobs]
            assert seen == [3, 6, 9, 11]
            cut = r.run(jobs, stop=lambda res: res[0] == 16, chunk=3)    # job 4 is in the second chunk
            assert [c[0] for c in cut] == [j * j for j in range(6)]
    with validation_runner(package, workers=1) as r:
        assert r.fn is run_one
