"""Software in the loop: the closed loop of plant, network, C and twin, scalar and batched; scenarios; MDF traces."""
