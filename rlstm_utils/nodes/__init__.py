"""The surveillance service on several nodes, over a NATS JetStream broker (docs/scale.md).

A **router** (:mod:`.router`) reads the ground stations' SBS feed, applies the feed clock and the
batch grid once for everyone, and publishes each batch of reports to the subject of every block
whose block-plus-halo holds the report's cell (:mod:`.layout`); a **node** (:mod:`.node`) runs the
service of :mod:`rlstm_utils.surveillance` on its block's subject and publishes the alerts it owns
(the pair's midpoint cell lies in its block); one **alerts** consumer (:mod:`.alerts`) writes them
as ``follow --alerts`` does. :mod:`.broker` holds the streams, the connection and a local
``nats-server`` for tests and ``make nodes``.
"""
