"""The bench rig: transports, the hub, the capture, the node processes of a run, the soak."""
