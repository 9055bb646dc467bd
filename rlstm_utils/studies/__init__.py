"""The studies layer: the chapters' protocols on top of the predictors -- scoring on shared pairs
(``evaluate``, ``metrics``), the paper's numbers and claims (``paper``), chapter 4's budget, chapter 5's
readings, chapter 6's step beyond the paper (``beyond``), the default learned model it trains
(``default_model``) and evaluating a user's own file (``user_data``; per look-ahead: ``horizons``; its
output folder: ``results_folder``)."""
