"""The paper's UAV surveillance system (its Fig. 1): the data processing centre behind the ground stations.

* :mod:`.sbs`           -- SBS-1 / BaseStation text: a parser over any iterable of lines, and a writer;
* :mod:`.feed`          -- sources of lines and reports: a file replayed at its own pace, a TCP client;
* :mod:`.clock`         -- the feed clock that one bad timestamp cannot move;
* :mod:`.tracks`        -- one track per hex ident, cleaned online, in ring buffers, with its sub-airspace;
* :mod:`.predict`       -- prediction for all active tracks at once, at given future times;
* :mod:`.uncertainty`   -- each track's own spread, calibrated per predictor (normalised conformal);
* :mod:`.probability`   -- the probability that a pair loses separation within the look-ahead;
* :mod:`.conflicts`     -- closest-approach geometry over all pairs, error radii, the alert book;
* :mod:`.alert_classes` -- each encounter's alerts judged against the truth (correct, short, late, ...);
* :mod:`.sink`          -- where alert records go: whole lines, flushed, appended, locked;
* :mod:`.signals`       -- SIGTERM / SIGINT stop in order, SIGHUP reopens;
* :mod:`.service`       -- the service loop owning tracks, predictors and alerts, with status and summary;
* :mod:`.scenario`      -- missions with planned encounters and near misses, and their ground truth;
* :mod:`.mixture`       -- the live online mixture behind the service's interface;
* :mod:`.cli`           -- the ``follow`` command and the scenario / SBS writers;
* :mod:`.study`         -- chapter 7's experiments: the scenario through ``follow``, scores, throughput;
* :mod:`.plots`         -- chapter 7's figures: Fig. 1, the alert map and timeline, scores, latency.
"""
