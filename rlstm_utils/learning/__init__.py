"""The learning layer: the recurrent cells (``models``), many copies trained in lockstep (``fast`` in
PyTorch, ``native`` over the C kernels in ``_kernels.c``), pretraining (``training``), the paper's online
loop, Algorithm 1 (``online``), and checkpoints."""
