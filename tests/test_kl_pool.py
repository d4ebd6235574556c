"""KLProcessPool: the forked KL workers give bitwise the in-process estimates, fail loudly, and
never outlive their pool."""

from __future__ import annotations

import os
import signal

import pytest
import torch

from torchrl_flair.divergence import knn_kl_divergence, knn_self_distances
from torchrl_flair.mixture import KLProcessPool


def _samples(*shape, seed=0, shift=0.0):
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed)) + shift


@pytest.mark.parametrize("processes", [0, 1, 2])
def test_pool_equals_one_call(processes):
    p = _samples(600, 3, seed=1)
    q = _samples(7, 500, 3, seed=2, shift=0.4)
    want = knn_kl_divergence(p, q)
    with KLProcessPool(p, processes=processes) as pool:
        assert pool.processes == processes
        for _ in range(2):  # the workers serve round after round
            got = pool(q)
            assert got.dtype == want.dtype and torch.equal(got, want)
        assert torch.equal(pool(q[:1]), want[:1])  # one candidate: no split
        assert torch.equal(pool(q[:2]), want[:2])
    assert pool.processes == 0


def test_pool_options_and_given_self_distances():
    p = _samples(400, 2, seed=3)
    q = _samples(4, 300, 2, seed=4)
    rho = knn_self_distances(p, k=5, metric="euclidean")
    with KLProcessPool(p, k=5, metric="euclidean", processes=1, self_distances=rho) as pool:
        assert torch.equal(pool(q), knn_kl_divergence(p, q, k=5, metric="euclidean"))


def test_pool_reports_worker_errors_and_deaths():
    p = _samples(300, 2, seed=5)
    pool = KLProcessPool(p, processes=1)
    try:
        bad = _samples(4, 200, 2, seed=6)
        bad[3, 0, 0] = float("nan")  # lands in the worker's half
        with pytest.raises(RuntimeError, match="KL worker failed: ValueError.*NaN"):
            pool(bad)
        good = _samples(4, 200, 2, seed=7)
        assert torch.equal(pool(good), knn_kl_divergence(p, good))  # still serving
        proc, _ = pool._workers[0]
        os.kill(proc.pid, signal.SIGKILL)
        proc.join(timeout=5)
        with pytest.raises(RuntimeError, match="died"):
            pool(good)
    finally:
        pool.close()
    pool.close()  # idempotent


def test_pool_rejects_bad_arguments():
    with pytest.raises(ValueError, match=r"p must be a tensor \[n, d\]"):
        KLProcessPool(torch.zeros(2, 10, 2))
    with pytest.raises(ValueError, match="processes must be an int >= 0"):
        KLProcessPool(torch.randn(10, 2), processes=-1)
    with pytest.raises(ValueError, match="processes must be an int >= 0"):
        KLProcessPool(torch.randn(10, 2), processes=True)
    with pytest.raises(ValueError, match="needs more than k=3"):
        KLProcessPool(torch.randn(3, 2), processes=1)


def test_workers_stop_with_the_pool():
    pool = KLProcessPool(_samples(200, 2), processes=2)
    procs = [proc for proc, _ in pool._workers]
    assert all(proc.is_alive() and proc.daemon for proc in procs)
    pool.close()
    assert not any(proc.is_alive() for proc in procs)


def test_search_default_uses_a_worker_only_where_it_pays(monkeypatch):
    from torchrl_flair.mixture.search import _auto_kl_processes

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    assert _auto_kl_processes(10, 3000) == 1
    assert _auto_kl_processes(10, 999) == 0  # small rounds: not worth a fork
    assert _auto_kl_processes(1, 3000) == 0  # nothing to share
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert _auto_kl_processes(10, 3000) == 0  # one CPU


def test_no_worker_inside_a_daemonic_process(monkeypatch):
    import multiprocessing

    from torchrl_flair.mixture.search import _auto_kl_processes

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(multiprocessing.current_process(), "daemon", True, raising=False)
    assert _auto_kl_processes(10, 3000) == 0


def test_search_falls_back_when_no_worker_can_start(monkeypatch):
    from flair_envs.experts import inverted_pendulum_styles

    import torchrl_flair.mixture.search as search
    from torchrl_flair.mixture import optimize_mixture
    from torchrl_flair.modules import PolicyBank

    def refuse(*args, **kwargs):
        raise OSError("Resource temporarily unavailable")

    monkeypatch.setattr(search, "KLProcessPool", refuse)
    monkeypatch.setattr(search, "_auto_kl_processes", lambda candidates, states: 1)
    bank = PolicyBank(inverted_pendulum_styles(2))
    demo = _samples(150, 4, seed=8)
    kw = {"epsilon": 1e-9, "max_episodes": 12, "num_envs": 6, "horizon": 30, "progress": False}
    with pytest.warns(RuntimeWarning, match="could not start a KL worker"):
        auto = optimize_mixture(demo, bank, "InvertedPendulum", **kw)
    assert auto == optimize_mixture(demo, bank, "InvertedPendulum", kl_processes=0, **kw)
    with pytest.raises(OSError, match="Resource temporarily"):
        optimize_mixture(demo, bank, "InvertedPendulum", kl_processes=1, **kw)
