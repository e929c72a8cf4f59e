"""Training the Laplacian network: configs, presets, the loop, logging, distributed runs."""
