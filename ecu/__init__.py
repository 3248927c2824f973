"""The ECU: the discrete observers, the sliding-mode controller and the node that runs them on the bus."""
