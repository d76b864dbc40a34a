"""Code generator and verifier for a networked GPC of an electro-hydraulic wet clutch."""

from codegen.base.blas_kernels import pin_openblas_kernels

# Before any module imports numpy: the same OpenBLAS kernels on every x86-64 CPU, so a design,
# an identified model and a campaign's tables are the same bytes on every machine.
pin_openblas_kernels()

__all__ = ["__version__"]

__version__ = "0.1.0"
