"""The exact pass: item buffers, converged visible solid angles, sweeps and renders."""
