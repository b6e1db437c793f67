"""The splat engine: Gaussian model, one rasteriser interface (PyTorch on CPU, gsplat on
CUDA), training, files. Imports only numpy, torch and gsplat (docs/design.md)."""
