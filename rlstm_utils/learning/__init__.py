"""The learning layer: the recurrent cells (``models``), many copies trained in lockstep (``fast`` in
PyTorch, ``native`` over the C kernels in ``_kernels.c``; the IMM filter's in ``_imm.c``), pretraining
(``training``), the paper's online loop, Algorithm 1 (``online``), and checkpoints."""
