"""The emit stage: the render context, the Jinja templates (package data), codegen build, the MISRA record, the A2L."""
