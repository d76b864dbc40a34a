"""Other instruction sets: ARMv7 under qemu-user and Cortex-M under qemu-system-arm (PIL), with the runner's stimulus and response."""
