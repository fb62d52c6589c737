"""PoseGPT: product-quantized motion auto-encoder and GPT prior for 3D human motion."""

__version__ = "0.1.0"
