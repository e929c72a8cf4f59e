"""The Ray engine, and workflow files (*.toml) naming whole datasets: checker and runner."""
