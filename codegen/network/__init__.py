"""The network stage: delay realisations and links, the buffered receiver, CAN delay bounds, the CAN frames' C."""
