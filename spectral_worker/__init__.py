"""The spectral worker: learns Laplacian eigenfunctions from the state-graph stream (not built yet)."""
