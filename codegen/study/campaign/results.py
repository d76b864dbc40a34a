"""Campaign results on disk: one Parquet file per chunk, written atomically, checked on resume, read back whole.

Layout of the output folder::

    manifest.json                the campaign's digest, chunk count and row schema (written first)
    chunks/chunk_000000.parquet  the rows of chunk 0 (one per closed-loop run), and so on

A chunk file is written to a temporary file beside it and renamed into
place as soon as its chunk finishes (:func:`codegen.base.files.write_files_atomic`),
so a killed campaign leaves whole chunk files only. Each carries, in its
Parquet key-value metadata, the campaign digest and its chunk index:
``--resume`` keeps a file when both match and it reads back, and runs the
others. Encoding is deterministic (fixed column order, zstd, no
timestamps): the same plan gives byte-identical files, on any executor.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from codegen.base.files import write_files_atomic, write_text_atomic
from codegen.study.campaign.metrics import METRICS
from codegen.study.campaign.plan import CampaignPlan

__all__ = ["ID_COLUMNS", "chunk_path", "run_id", "columns", "encode_chunk", "read_chunk", "valid_chunks",
           "write_chunk", "write_manifest", "read_manifest", "load_rows", "MANIFEST"]

MANIFEST = "manifest.json"
ID_COLUMNS = ("run_id", "variant", "controller", "network", "scenario", "run", "seed", "chunk", "equilibrium", "y0_m")
_META_KEY = b"codegen.campaign"


def chunk_path(out_dir: Path | str, index: int) -> Path:
    return Path(out_dir) / "chunks" / f"chunk_{index:06d}.parquet"


def run_id(variant: str, network: str, scenario: str, run: int) -> str:
    """``variant/network/scenario/run``: the id ``--replay`` takes (names hold no '/')."""
    return f"{variant}/{network}/{scenario}/{run}"


def columns(plan: CampaignPlan) -> tuple[str, ...]:
    """Every column of a row, in file order."""
    return ID_COLUMNS + tuple(f"p_{d.name}" for d in plan.spec.parameters) + METRICS + ("stable",)


def _schema(plan: CampaignPlan):
    import pyarrow as pa

    types = {"run_id": pa.string(), "variant": pa.string(), "controller": pa.string(), "network": pa.string(),
             "scenario": pa.string(), "run": pa.int64(), "seed": pa.int64(), "chunk": pa.int32(),
             "equilibrium": pa.bool_(), "stable": pa.bool_()}
    return pa.schema([(c, types.get(c, pa.float64())) for c in columns(plan)])


def _meta(plan: CampaignPlan, index: int) -> bytes:
    r = plan.chunk_runs(index)
    return json.dumps({"digest": plan.digest, "chunk": index, "runs": [r.start, r.stop]}, sort_keys=True).encode()


def encode_chunk(plan: CampaignPlan, index: int, cols: dict) -> tuple[bytes, int]:
    """The Parquet bytes of one chunk's rows (``cols`` as :func:`codegen.study.campaign.chunks.simulate_cells` gives)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = len(cols["run"])
    data = dict(cols)
    data["run_id"] = [run_id(v, c, s, int(r)) for v, c, s, r in zip(cols["variant"], cols["network"],
                                                                     cols["scenario"], cols["run"])]
    data["chunk"] = np.full(n, index, dtype=np.int32)
    schema = _schema(plan).with_metadata({_META_KEY: _meta(plan, index)})
    table = pa.Table.from_arrays([pa.array(data[c], type=schema.field(c).type) for c in schema.names], schema=schema)
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd", use_dictionary=True, write_statistics=False)
    return buf.getvalue(), n


def write_chunk(out_dir: Path | str, index: int, blob: bytes) -> Path:
    """Write one chunk file atomically (temporary file, fsync, rename)."""
    path = chunk_path(out_dir, index)
    write_files_atomic({path: blob})
    return path


def read_chunk(plan: CampaignPlan, path: Path | str, index: int):
    """The chunk's table when ``path`` is a readable chunk ``index`` of this campaign, else None."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (OSError, ValueError):  # a torn or foreign file (pyarrow's errors subclass these): run it again
        return None
    meta = (table.schema.metadata or {}).get(_META_KEY)
    if meta != _meta(plan, index) or table.schema.remove_metadata() != _schema(plan):
        return None
    return table


def valid_chunks(plan: CampaignPlan, out_dir: Path | str) -> set[int]:
    """Indices of the chunks already in ``out_dir`` for this campaign (what ``--resume`` keeps)."""
    return {i for i in range(plan.n_chunks)
            if chunk_path(out_dir, i).is_file() and read_chunk(plan, chunk_path(out_dir, i), i) is not None}


def write_manifest(plan: CampaignPlan, out_dir: Path | str) -> None:
    text = json.dumps({"digest": plan.digest, "chunks": plan.n_chunks, "runs": plan.spec.runs,
                       "chunk_runs": plan.spec.chunk_runs, "rows": plan.spec.rows,
                       "columns": list(columns(plan))}, indent=1, sort_keys=True) + "\n"
    write_text_atomic(Path(out_dir) / MANIFEST, text)


def read_manifest(out_dir: Path | str) -> dict | None:
    try:
        return json.loads((Path(out_dir) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def load_rows(plan: CampaignPlan, out_dir: Path | str) -> dict[str, np.ndarray]:
    """Every row of the campaign, chunk by chunk, as numpy columns (strings as object arrays).

    Raises
    ------
    FileNotFoundError
        When a chunk is missing or not of this campaign.
    """
    import pyarrow as pa

    tables = []
    for i in range(plan.n_chunks):
        t = read_chunk(plan, chunk_path(out_dir, i), i)
        if t is None:
            raise FileNotFoundError(f"{chunk_path(out_dir, i)}: missing or not of this campaign; run it again "
                                    f"(--resume runs only the missing chunks)")
        tables.append(t)
    table = pa.concat_tables(tables)
    out = {}
    for name in table.column_names:
        col = table.column(name)
        if pa.types.is_string(col.type):
            out[name] = np.array(col.to_pylist(), dtype=object)
        else:
            out[name] = col.to_numpy()
    return out
