"""Encounters and what the alerts are judged on: chapters 7 and 8, the benchmarks, the look-ahead network's training.

* :mod:`.scenario`           -- chapter 7's missions with planned encounters and near misses, and their truth;
* :mod:`.scenario_study`     -- the scenario through ``follow``, scored against the truth, and throughput;
* :mod:`.scenario_plots`     -- chapter 7's figures: Fig. 1, the alert map and timeline, scores, latency;
* :mod:`.generator`          -- chapter 8's seeded model of encounters inside UAV flight patterns;
* :mod:`.alert_classes`      -- each encounter's alerts judged against the truth (correct, short, late, ...);
* :mod:`.operating`          -- one run of the service, every alert threshold replayed;
* :mod:`.pattern_study`      -- detectors judged on pattern encounters, operating points chosen on validation;
* :mod:`.coverage`           -- prediction error and spread coverage per look-ahead and flight pattern;
* :mod:`.pattern_plots`      -- chapter 8's figures;
* :mod:`.recorded`           -- a recorded ADS-B collection as a feed, and its truth from its own future;
* :mod:`.lookahead_training` -- training the look-ahead network (:mod:`rlstm_utils.predictors.lookahead`);
* :mod:`.lookahead_spread`   -- its own spread, a quantile network, and the network served with it.
"""
