"""What the ground stations send: ADS-B reports as receivers serve them, parsed and written.

* :mod:`.sbs`  -- SBS-1 / BaseStation text (port 30003): a parser over any iterable of lines, and a writer;
* :mod:`.feed` -- sources of lines and reports: a recorded file replayed at its own pace, a TCP client.
"""
