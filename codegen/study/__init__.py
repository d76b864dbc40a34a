"""The study stage: closed loops on one plant interface and one batch engine, compare, validation, tune, campaigns, figures."""
