"""frischd: the daemon hosting named estimator sessions over zenoh."""
