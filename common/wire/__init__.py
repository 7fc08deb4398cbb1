"""The wire: what processes say to each other, and where.

* :mod:`~scenaug.common.wire.messages`: the typed messages, validated on construction;
* :mod:`~scenaug.common.wire.codec` and :mod:`~scenaug.common.wire.reader`: msgpack
  encoding, and decoding within schema bounds, with rejections counted per reason;
* :mod:`~scenaug.common.wire.topics`: every key expression of a run;
* :mod:`~scenaug.common.wire.vocabulary`: roles, outcomes and metric names, each
  defined once.
"""
