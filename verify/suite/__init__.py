"""``codegen verify`` as a library call: every check of the C in a folder against a config, collected in one report.

For each variant in the folder (prefix, delay method, real type read from
the C itself): the interface (header macros) against the config's design;
every scenario in closed loop with the C and the twin compared bit for
bit each sample (:mod:`verify.sil.loop`); the same recorded vectors on ARM
under qemu-user (:mod:`verify.targets.arm`), compared with the twin; the per-step
regression of the C against the design-level GPC and the closed-loop
comparison of float32 against float64 and of float64 against the design
(:mod:`verify.regression.bounds`, :mod:`verify.regression.closed_loop`); and the golden vectors
(:mod:`verify.regression.golden`).
The C of the other real type is rendered from the config into the build
folder for those comparisons only; everything that is verified is the C
in the folder.

Everything that executes C on the host runs in a child process, one per
variant (:mod:`verify.binding.isolation`): loading the cffi module, the scenarios
with their regression, the directed and coverage vectors and the golden
replay (:func:`verify.suite.host.host_checks`). A crash, an abort or a hang of the C is a
failed verification of that variant (:attr:`VariantResult.fault`, with the
phase, the sample and its inputs); the other variants still run and the
report is still written. The ARM and Cortex-M replays already run the C
in processes of their own (qemu) and stay in the parent, with the
object-code rules and the writing of golden vectors
(:mod:`verify.suite.target_checks`).

Modules: :mod:`.model` (the options and the results), :mod:`.run`
(:func:`verify_c_dir`, the run per variant), :mod:`.host` (the child's
checks), :mod:`.target_checks` (the checks off the host).
"""

from verify.binding.isolation import Timeout
from verify.suite.model import ARM_MODES, ScenarioResult, VariantResult, VerifyOptions, VerifyReport
from verify.suite.run import verify_c_dir

__all__ = ["ARM_MODES", "Timeout", "ScenarioResult", "VariantResult", "VerifyOptions", "VerifyReport", "verify_c_dir"]
