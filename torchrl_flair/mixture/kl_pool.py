"""Share a round's k-NN KL estimates with worker processes: :class:`KLProcessPool`.

The mixture search scores one fixed sample ``p`` (the demonstration) against the rollouts of
every candidate of a round. The estimator issues many mid-sized torch ops with Python between
them, so threads do not scale (two threads measured 1.1× on two cores: the Python part holds
the GIL); processes do. The pool forks its workers once, after ``p`` and its within-sample
distances are known (they are inherited, not sent), and then cuts each batch of ``q`` into
``processes + 1`` contiguous parts: part 0 is computed in the calling process, the others in
the workers, in parallel; the parts travel through shared memory. The estimates are bitwise the
ones of one :func:`~torchrl_flair.divergence.knn_kl_divergence` call over the whole batch.
"""

from __future__ import annotations

import contextlib
import signal
from typing import Any

import torch
from torch import Tensor

# imported here, not in the worker: a forked child must not need the import lock, which another
# thread of the parent may have held at the fork
from torchrl_flair.divergence import knn_kl_divergence, knn_self_distances

__all__ = ["KLProcessPool"]


def _serve(conn: Any, p: Tensor, rho: Tensor, k: int, metric: str) -> None:
    """Worker loop: receive a ``q`` batch, send back ``("ok", kl)`` or ``("error", text)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    torch.set_num_threads(1)
    while True:
        try:
            q = conn.recv()
        except (EOFError, OSError):
            break
        if q is None:
            break
        try:
            kl = knn_kl_divergence(p, q, k=k, metric=metric, self_distances=rho)
            conn.send(("ok", kl))
        except Exception as exc:  # reported to the parent, which raises it
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
    conn.close()


class KLProcessPool:
    """k-NN KL(p ‖ q_c) of one fixed sample ``p`` against batches ``q [C, m, d]``, the batch
    shared between this process and ``processes`` forked worker processes.

    Each call returns exactly ``knn_kl_divergence(p, q, k, metric)`` (bitwise: the same kernel
    on the same rows). Workers are started at construction (``fork``, Linux/macOS; a few ms)
    and live until :meth:`close` (or the end of a ``with`` block); they ignore ``SIGINT`` and
    are daemons, so they never outlive the parent. With ``processes=0`` nothing is forked and
    every call runs in the calling process.

    Measured on the 2-core box (one torch thread per process): two processes scoring 50
    candidates each at the same time took 0.97–1.09 s each, one alone 0.80–1.01 s; in the
    mixture search (``benchmarks/mixture_search.py``, 30–300 envs) one worker cut the KL time
    to 0.46–0.73×.

    Args:
        p: the fixed sample ``[n, d]`` (e.g. the demonstration's states), finite, ``n > k``.

    Keyword Args:
        k: the estimator's neighbour. Default ``3``.
        metric: ``"chebyshev"`` (default, the reference's) or ``"euclidean"``.
        processes: worker processes besides the caller. Default ``1``.
        self_distances: ``knn_self_distances(p, k, metric)`` if already computed.

    Raises:
        ValueError: for a ``p`` that is not ``[n, d]``, a bad ``processes`` or what
            :func:`~torchrl_flair.divergence.knn_self_distances` rejects.
        RuntimeError: from a call whose worker failed or died.

    Examples:
        >>> import torch
        >>> from torchrl_flair.divergence import knn_kl_divergence
        >>> from torchrl_flair.mixture import KLProcessPool
        >>> g = torch.Generator().manual_seed(0)
        >>> demo, rollouts = torch.randn(500, 2, generator=g), torch.randn(6, 400, 2, generator=g)
        >>> with KLProcessPool(demo, processes=1) as kl:
        ...     torch.equal(kl(rollouts), knn_kl_divergence(demo, rollouts))
        True
    """

    def __init__(
        self,
        p: Tensor,
        *,
        k: int = 3,
        metric: str = "chebyshev",
        processes: int = 1,
        self_distances: Tensor | None = None,
    ) -> None:
        if not isinstance(p, Tensor) or p.dim() != 2:
            raise ValueError(f"p must be a tensor [n, d], got {getattr(p, 'shape', type(p))}")
        if isinstance(processes, bool) or not isinstance(processes, int) or processes < 0:
            raise ValueError(f"processes must be an int >= 0, got {processes!r}")
        self.p, self.k, self.metric = p, k, metric
        if self_distances is None:
            self_distances = knn_self_distances(p, k=k, metric=metric)
        self.rho = self_distances
        self._workers: list[tuple[Any, Any]] = []
        if processes:
            import torch.multiprocessing as mp

            ctx = mp.get_context("fork")
            try:
                for _ in range(processes):
                    parent, child = ctx.Pipe()
                    proc = ctx.Process(
                        target=_serve, args=(child, p, self.rho, k, metric), daemon=True
                    )
                    proc.start()
                    child.close()
                    self._workers.append((proc, parent))
            except BaseException:
                self.close()
                raise

    @property
    def processes(self) -> int:
        """The worker processes running besides the caller."""
        return len(self._workers)

    def __call__(self, q: Tensor) -> Tensor:
        """``[C]``: KL(p ‖ q[c]) for every ``c`` of ``q [C, m, d]``."""

        def here(part: Tensor) -> Tensor:
            return knn_kl_divergence(
                self.p, part, k=self.k, metric=self.metric, self_distances=self.rho
            )

        if not self._workers or not isinstance(q, Tensor) or q.dim() != 3 or q.shape[0] < 2:
            return here(q)
        parts = q.tensor_split(min(len(self._workers) + 1, q.shape[0]))
        busy = []
        try:
            for (proc, conn), part in zip(self._workers, parts[1:], strict=False):
                if not proc.is_alive():
                    raise RuntimeError(f"KL worker {proc.pid} died (exit code {proc.exitcode})")
                try:
                    conn.send(part.contiguous().clone())
                except OSError as exc:
                    raise RuntimeError(f"KL worker {proc.pid} died ({exc})") from exc
                busy.append((proc, conn))
            results = [here(parts[0])]
        finally:  # collect every answer, so no stale one is left in a pipe
            answers = []
            for proc, conn in busy:
                try:
                    answers.append(conn.recv())
                except (EOFError, OSError):
                    answers.append(("error", f"worker {proc.pid} died (exit {proc.exitcode})"))
        for status, value in answers:
            if status != "ok":
                raise RuntimeError(f"KL worker failed: {value}")
            results.append(value)
        return torch.cat(results)

    def close(self) -> None:
        """Stops the workers (idempotent)."""
        for proc, conn in self._workers:
            with contextlib.suppress(OSError, ValueError):
                conn.send(None)
                conn.close()
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=5)
        self._workers = []

    def __enter__(self) -> KLProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()
