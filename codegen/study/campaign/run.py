"""Running a campaign: the chunks through an executor, each written as it finishes, resumable.

:func:`run_campaign` writes the manifest, submits the chunks that are not
already done (``resume``) to the executor, at most two per worker in
flight, and writes each chunk's file in this process the moment its result
arrives, so workers need no access to the output folder. A chunk that
fails stops the campaign (the chunks already written stay, ``--resume``
continues from them).
"""

from __future__ import annotations

import concurrent.futures as cf
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from codegen.base.errors import CodegenError
from codegen.study.campaign.chunks import run_chunk
from codegen.study.campaign.executors import ChunkExecutor
from codegen.study.campaign.plan import CampaignPlan
from codegen.study.campaign.results import chunk_path, read_manifest, valid_chunks, write_chunk, write_manifest

__all__ = ["CampaignError", "CampaignRun", "check_out_dir", "run_campaign"]


class CampaignError(CodegenError):
    """A campaign cannot run as asked (an output folder of another campaign with --resume, ...)."""


@dataclass
class CampaignRun:
    """What ran: chunks run and kept, wall time, and the chunks' summed timings."""

    ran: int
    kept: int
    wall_s: float
    timing: dict = field(default_factory=dict)
    chunk_s: list = field(default_factory=list)


def check_out_dir(out_dir: Path | str) -> Path:
    """The output folder, checked as every command's (:func:`codegen.base.files.check_output`) before any work.

    Raises
    ------
    codegen.base.files.OutputError
        A file, the current folder or one holding it, or not writable.
    """
    from codegen.base.files import check_output

    check_output(out_dir, folder=True)
    return Path(out_dir).absolute()


def run_campaign(plan: CampaignPlan, out_dir: Path | str, executor: ChunkExecutor, *, resume: bool = False,
                 progress: Callable[[int, int], None] | None = None) -> CampaignRun:
    """Run every chunk of ``plan`` not yet in ``out_dir`` (all of them unless ``resume``).

    Raises
    ------
    CampaignError
        ``resume`` into a folder whose manifest is of another campaign.
    Exception
        The first chunk's error, after the chunks done are written.
    """
    out = check_out_dir(out_dir)
    keep: set[int] = set()
    if resume:
        man = read_manifest(out)
        if man is not None and man.get("digest") != plan.digest:
            raise CampaignError(f"{out_dir}: --resume: the folder holds another campaign (digest "
                                f"{str(man.get('digest'))[:12]}…, this spec {plan.digest[:12]}…); run without "
                                f"--resume or choose another --out")
        keep = valid_chunks(plan, out)
    write_manifest(plan, out)
    todo = [i for i in range(plan.n_chunks) if i not in keep]
    total, done = plan.n_chunks, len(keep)
    if progress is not None:
        progress(done, total)
    t0 = time.perf_counter()
    run = CampaignRun(ran=0, kept=len(keep), wall_s=0.0)
    shared = executor.share(plan) if todo else plan
    window = 2 * max(1, executor.workers)
    pending: dict[cf.Future, int] = {}
    queue = list(reversed(todo))
    try:
        while queue or pending:
            while queue and len(pending) < window:
                i = queue.pop()
                pending[executor.executor.submit(run_chunk, shared, i)] = i
            finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            order = sorted(finished, key=pending.__getitem__)
            for fut in order:
                del pending[fut]
            # Every chunk that finished is written before a failed one's error (as raised in the worker) stops us.
            failed = [f for f in order if f.exception() is not None]
            for fut in order:
                if fut.exception() is not None:
                    continue
                res = fut.result()
                write_chunk(out, res.index, res.blob)
                run.ran += 1
                run.chunk_s.append(res.timing.get("total_s", 0.0))
                for k, v in res.timing.items():
                    run.timing[k] = run.timing.get(k, 0.0) + v
                done += 1
                if progress is not None:
                    progress(done, total)
            if failed:
                raise failed[0].exception()
    finally:
        for fut in pending:
            fut.cancel()
    _remove_stale(out, plan.n_chunks)
    run.wall_s = time.perf_counter() - t0
    return run


def _remove_stale(out: Path, n: int) -> None:
    """Chunk files beyond this campaign's count (of a larger earlier one in the same folder)."""
    folder = out / "chunks"
    if not folder.is_dir():
        return
    ours = {chunk_path(out, i).name for i in range(n)}
    for p in folder.glob("chunk_*.parquet"):
        if p.name not in ours:
            p.unlink()
