"""The paper's UAV surveillance system (its Fig. 1): the data processing centre behind the ground stations.

Its input is :mod:`rlstm_utils.feeds` (SBS text, a recorded file or a receiver); its studies are
:mod:`rlstm_utils.encounters`.

* :mod:`.clock`           -- the feed clock that one bad timestamp cannot move;
* :mod:`.tracks`          -- one track per hex ident, cleaned online, in ring buffers, with its sub-airspace;
* :mod:`.predict`         -- prediction for all active tracks at once, at given future times;
* :mod:`.mixture_adapter` -- chapter 6's online mixture behind the service's predictor interface;
* :mod:`.uncertainty`     -- each track's own spread, calibrated per predictor (normalised conformal);
* :mod:`.probability`     -- the probability that a pair loses separation within the look-ahead;
* :mod:`.conflicts`       -- closest-approach geometry over all pairs, error radii, the alert book;
* :mod:`.sink`            -- where alert records go: whole lines, flushed, appended, locked;
* :mod:`.signals`         -- SIGTERM / SIGINT stop in order, SIGHUP reopens;
* :mod:`.service`         -- the service loop owning tracks, predictors and alerts, with status and summary;
* :mod:`.calibration`     -- the radii and spreads a run calibrates once and keeps beside ``--calibration``;
* :mod:`.setup`           -- ``follow``'s models and probe as one typed config, and the service built from it;
* :mod:`.runner`          -- a run: the feed through the service to its outputs, with its exit status.

What an operator looks at is :mod:`rlstm_utils.screen`.
"""
