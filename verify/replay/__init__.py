"""Back-to-back check of an ECU's recorded log: reading it, replaying it through the twin (and the C), the diagnosis, the report."""
