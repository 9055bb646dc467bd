"""The core layer, below every other: frozen settings (``config``, ``profiles``), the error hierarchy
(``errors``), the checks of every option and notebook parameter (``validate``) and the project's paths
(``paths``). It imports nothing else from the package."""
