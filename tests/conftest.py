"""Loaded before the test modules: codegen's init chooses the OpenBLAS kernels before any test module
imports numpy (docs/decisions.md#reproducible-blas), as the command line does."""

import codegen  # noqa: F401
