"""The base stage: the config schema and its checks, limits, input reading, atomic files, C names, the network and CAN tables, package data, errors."""
