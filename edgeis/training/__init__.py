"""Training the compact Mask R-CNN on synthetic scenes: data, schedule, checkpoints, scoring.

Modules: ``split`` (which scene seeds train and which are held out), ``data`` (frames -> targets),
``checkpoint`` (atomic, resumable state and the exported segmenter checkpoint), ``evaluate``
(held-out mask IoU), ``loop`` (the training loop), ``command`` (``edgeis train``), ``tune``
(the inference settings calibrated on validation scenes).
"""
