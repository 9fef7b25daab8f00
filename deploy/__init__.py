"""Launch files for the service (process-compose format) and a runner that executes them."""
