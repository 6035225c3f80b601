"""Inference: what a trained model needs to complete a map, and nothing of its training.

- :mod:`~flatlands.inference.evidence`: pooling the evidence to a model's resolution and
  the network input ``[F_obs, U]``;
- :mod:`~flatlands.inference.family`: :class:`ModelFamily` (config, networks, inference
  rule) and the registry by method name;
- :mod:`~flatlands.inference.deterministic`: ``unet``, ``pconv_unet``, ``lama``;
- :mod:`~flatlands.inference.generative`: the samplers (solver + guidance + clamping);
- :mod:`~flatlands.inference.model_folder`: checked loading of model folders;
- :mod:`~flatlands.inference.onnx_runtime`: the networks exported to and run by ONNX
  Runtime (:data:`RUNTIMES`).
"""

SOLVERS: tuple[str, ...] = ("heun", "euler", "ddim")
"""Every sampler family's solvers (each family has some: the flow families heun and euler,
diffusion ddim)."""

RUNTIMES: tuple[str, ...] = ("torch", "onnx")
"""The network runtimes: PyTorch itself, or ONNX Runtime on the CPU (here, so the command
line can name them without importing torch)."""
