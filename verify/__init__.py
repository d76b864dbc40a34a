"""Software-in-the-loop verification of the generated C against the Python reference."""

# First: codegen's init chooses the OpenBLAS kernels, which must happen before numpy loads.
import codegen  # noqa: F401
