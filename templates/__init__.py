"""Jinja2 templates of the generated files: package data of codegen.emit (installed as codegen.emit.templates)."""
