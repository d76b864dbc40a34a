"""Tests of codegen.study.campaign.executors, .run and .results: the same files on every executor, resumable, atomic.

The Dask test starts a real ``dask.distributed.LocalCluster`` of 2 worker
processes (one thread each) on the loopback interface without a
dashboard: processes, not threads, because that is what a cluster is
(separate interpreters, the plan and the results pickled across) and
because the simulator's kernels hold the GIL.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
from pathlib import Path

import pytest

from test_campaign_spec import write_spec

from codegen.study.campaign.executors import ChunkExecutor, InlineExecutor, open_executor
from codegen.study.campaign.plan import make_plan
from codegen.study.campaign.results import MANIFEST, chunk_path, load_rows, read_chunk, valid_chunks
from codegen.study.campaign.run import CampaignError, run_campaign
from codegen.study.campaign.spec import load_spec


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    return make_plan(load_spec(write_spec(tmp_path_factory.mktemp("spec"))))


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


class Recording(cf.Executor):
    """The in-process executor, noting which chunks it was given."""

    def __init__(self):
        self.inner, self.indices = InlineExecutor(), []

    def submit(self, fn, /, *args, **kwargs):
        self.indices.append(args[1])
        return self.inner.submit(fn, *args, **kwargs)


def inline() -> ChunkExecutor:
    return ChunkExecutor(InlineExecutor(), 1, "this process")


@pytest.fixture(scope="module")
def serial(plan, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "out"
    run = run_campaign(plan, out, inline())
    assert (run.ran, run.kept) == (3, 0)
    return out


def test_dask_and_local_processes_write_the_serial_files_bit_for_bit(plan, serial, tmp_path):
    ref = files_of(serial)
    assert set(ref) == {MANIFEST} | {f"chunks/chunk_00000{i}.parquet" for i in range(3)}
    with open_executor("local", 2) as ex:
        assert ex.workers == 2 and isinstance(ex.executor, cf.ProcessPoolExecutor)
        run_campaign(plan, tmp_path / "local", ex)
    with open_executor("dask", 2) as ex:
        assert "LocalCluster of 2 workers" in ex.description
        run_campaign(plan, tmp_path / "dask", ex)
    assert files_of(tmp_path / "local") == ref
    assert files_of(tmp_path / "dask") == ref
    # A rerun into the same folder rewrites the same bytes.
    run_campaign(plan, tmp_path / "dask", inline())
    assert files_of(tmp_path / "dask") == ref


def test_resume_runs_only_the_missing_torn_or_foreign_chunks(plan, serial, tmp_path):
    ref = files_of(serial)
    out = tmp_path / "out"
    out.mkdir()
    for name, blob in ref.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_bytes(blob)
    chunk_path(out, 0).unlink()  # never written
    chunk_path(out, 1).write_bytes(ref["chunks/chunk_000001.parquet"][:-100])  # torn
    assert valid_chunks(plan, out) == {2}
    rec = Recording()
    run = run_campaign(plan, out, ChunkExecutor(rec, 1, "recording"), resume=True)
    assert sorted(rec.indices) == [0, 1] and (run.ran, run.kept) == (2, 1)
    assert files_of(out) == ref
    rec = Recording()
    run_campaign(plan, out, ChunkExecutor(rec, 1, "recording"), resume=True)
    assert rec.indices == []


def test_an_interrupted_campaign_leaves_whole_chunks_and_resumes(plan, serial, tmp_path):
    out = tmp_path / "out"

    def stop_after_first(done, total):
        if done == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(plan, out, inline(), progress=stop_after_first)
    assert valid_chunks(plan, out) == {0} and not chunk_path(out, 1).exists()
    assert not [p for p in out.rglob("*.tmp")]
    run = run_campaign(plan, out, inline(), resume=True)
    assert (run.ran, run.kept) == (2, 1) and files_of(out) == files_of(serial)


def test_resume_refuses_a_folder_of_another_campaign(plan, serial, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    man = json.loads((serial / MANIFEST).read_text())
    man["digest"] = "0" * 64
    (out / MANIFEST).write_text(json.dumps(man))
    with pytest.raises(CampaignError, match="--resume: the folder holds another campaign"):
        run_campaign(plan, out, inline(), resume=True)


def test_rows_read_back_and_a_chunk_of_another_index_is_refused(plan, serial):
    rows = load_rows(plan, serial)
    assert len(rows["run_id"]) == plan.spec.rows == 48
    assert rows["run_id"][0] == "tuned/light/step_up_0.01/0" and list(rows["chunk"][:1]) == [0]
    assert read_chunk(plan, chunk_path(serial, 1), 2) is None


def test_a_failing_chunk_stops_the_campaign_with_its_own_error(plan, tmp_path):
    class Failing(cf.Executor):
        def submit(self, fn, /, *args, **kwargs):
            fut = cf.Future()
            if args[1] == 1:
                fut.set_exception(ValueError("chunk 1 failed"))
            else:
                fut.set_result(fn(*args, **kwargs))
            return fut

    with pytest.raises(ValueError, match="chunk 1 failed"):
        run_campaign(plan, tmp_path / "out", ChunkExecutor(Failing(), 1, "failing"))
    assert chunk_path(tmp_path / "out", 0).exists()
