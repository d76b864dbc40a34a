"""The shipped example configurations and DBC (installed as codegen.configs): what `codegen init` writes into a new project."""
