"""The report layer: the chapters run headless by papermill (``build``, ``chapters``), as tasks on worker
processes (``schedule``) in kernels forked from a warm process (``warmkernels``); the HTML index
(``index``), the figures (``plots``, ``diagrams``) and what one chapter hands the next (``artefacts``)."""
