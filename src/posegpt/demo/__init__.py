"""``python demo.py``: a local web page over a trained prior and its VQ (FastAPI, a static
page and a canvas 3D viewer of our own; see :mod:`posegpt.demo.server`)."""
