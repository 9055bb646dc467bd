"""Alerts judged off the training generator: an independent simulator, held-out families, tuned baselines, a peer.

* :mod:`.bluesky_sim`  -- BlueSky flies a scenario file the project writes; its states every 0.2 s;
* :mod:`.bluesky_set`  -- encounters inside BlueSky-flown missions, their ADS-B reports and truth (a test set);
* :mod:`.families`     -- held-out families of the generator: ADS-B parameters beyond every training range;
* :mod:`.leave_out`    -- a flight pattern held out: the look-ahead network trained without it;
* :mod:`.tuned`        -- the motion models' settings and spreads fitted where the network was fitted;
* :mod:`.peer`         -- BlueSky's own state-based conflict detection on the same SBS feed;
* :mod:`.stats`        -- bootstrap intervals by encounter, McNemar's paired test, reliability and Brier score;
* :mod:`.study`        -- operating points from validation, each frozen test set scored once at them;
* :mod:`.results_log`  -- one appended line per scoring of a frozen test set.
"""
