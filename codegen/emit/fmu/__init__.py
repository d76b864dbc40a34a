"""FMI 2.0 / 3.0 co-simulation FMUs of the generated controller (``codegen fmu``)."""

__all__: list[str] = []
