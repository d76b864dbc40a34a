"""The campaign plan: a checked spec with every variant designed once, its chunks and its digest.

The plan is what every chunk task receives (13 KiB pickled for the shipped spec): the
spec, one controller object per variant (the scalar reference objects of
:mod:`codegen.law.gpc`; the chunk builds their array twins), the
operating point and the chunk layout. The layout depends on the spec only
(``campaign.runs``, ``campaign.chunk_runs``), never on the executor or the
number of workers, so every executor produces the same files.

The digest (SHA-256) covers everything a run's numbers depend on: the code
version, the base and design configs as parsed (their file names left
out), the variants, network cases, distributions, scenarios, seeds,
chunking and ``requirements.error_time``; not the requirement bounds or the
report options, which only the report reads. Chunk files carry it, so
``--resume`` keeps exactly the chunks of the same campaign.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

from codegen import __version__
from codegen.base.errors import CodegenError
from codegen.study.campaign.spec import CampaignSpec, SpecError

__all__ = ["CampaignPlan", "make_plan", "campaign_digest"]


@dataclass(frozen=True)
class CampaignPlan:
    """A spec with its designed controllers (one per variant) and its chunk layout."""

    spec: CampaignSpec
    controllers: tuple  # one per spec.variants entry
    u0: float
    u_limits: tuple[float, float]
    digest: str

    @property
    def n_chunks(self) -> int:
        return self.spec.n_chunks

    def chunk_runs(self, index: int) -> range:
        """The draws (run indices) of chunk ``index``."""
        if not 0 <= index < self.n_chunks:
            raise IndexError(index)
        a = index * self.spec.chunk_runs
        return range(a, min(a + self.spec.chunk_runs, self.spec.runs))


def _bare(cfg):
    return dataclasses.replace(cfg, source="", notes=())


def campaign_digest(spec: CampaignSpec) -> str:
    """SHA-256 (hex) of what the runs of ``spec`` depend on (see the module docstring)."""
    parts = [
        f"codegen {__version__}",
        repr(_bare(spec.base)),
        repr(_bare(spec.design)),
        repr(tuple((v.name, v.controller, repr(_bare(v.config))) for v in spec.variants)),
        repr(spec.networks),
        repr(spec.parameters),
        repr(spec.scenarios),
        repr((spec.runs, spec.seed, spec.chunk_runs, spec.requirements.error_time)),
    ]
    return hashlib.sha256("\n".join(parts).encode("utf-8")).hexdigest()


def make_plan(spec: CampaignSpec) -> CampaignPlan:
    """Design every variant once.

    Raises
    ------
    SpecError
        A variant whose design fails (an unstable closed loop, ...), naming the variant.
    """
    from codegen.study.closedloop import make_controllers

    controllers = []
    for v in spec.variants:
        try:
            ctrls = make_controllers(v.config)
        except CodegenError as exc:
            raise SpecError(f"{spec.source}: variant {v.name}: {exc}") from None
        if v.controller not in ctrls:
            raise SpecError(f"{spec.source}: variant.{v.name}.controller: {v.controller!r} is not among this "
                            f"design's controllers ({', '.join(ctrls)})")
        controllers.append(ctrls[v.controller])
    d = spec.design
    return CampaignPlan(spec=spec, controllers=tuple(controllers), u0=float(d.model.u0),
                        u_limits=(float(d.actuator.u_min), float(d.actuator.u_max)), digest=campaign_digest(spec))
