"""The paper's UAV surveillance system (its Fig. 1): the data processing centre behind the ground stations.

* :mod:`.sbs`       -- SBS-1 / BaseStation text: a parser over any iterable of lines, and a writer;
* :mod:`.feed`      -- sources of lines and reports: a file replayed at its own pace, a TCP client;
* :mod:`.tracks`    -- one track per hex ident, cleaned online, in ring buffers, with its sub-airspace;
* :mod:`.predict`   -- prediction for all active tracks at once, at given future times;
* :mod:`.conflicts` -- closest-approach geometry over all pairs, error radii, the alert book;
* :mod:`.service`   -- the service loop owning tracks, predictors and alerts, with status and summary;
* :mod:`.scenario`  -- missions with planned encounters and near misses, and their ground truth;
* :mod:`.cli`       -- the ``follow`` command and the scenario / SBS writers;
* :mod:`.study`     -- chapter 7's experiments: the scenario through ``follow``, scores, throughput;
* :mod:`.plots`     -- chapter 7's figures: Fig. 1, the alert map and timeline, scores, latency.
"""
