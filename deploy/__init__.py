"""Launch files for the service and the runner that executes them (not built yet)."""
