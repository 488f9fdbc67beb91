"""What researchers run: cost tables (`python -m bench.cost`), sweeps, tables and plots."""
