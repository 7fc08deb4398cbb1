"""Monitoring: the only package that imports ``rerun``.

* :mod:`~scenaug.common.monitor.recording`: :class:`Monitor`, one per process, the
  recording every role logs into (a no-op when monitoring is off), and the rule
  that names every entity path;
* :mod:`~scenaug.common.monitor.episodes`: finished episodes, batched into columns;
* :mod:`~scenaug.common.monitor.sinks`: where the data goes (save, spawn, serve,
  connect), fallback, merging and reading ``.rrd`` files back;
* :mod:`~scenaug.common.monitor.view` and :mod:`~scenaug.common.monitor.blueprint`:
  the maps, the live world view and the viewer layout;
* :mod:`~scenaug.common.monitor.console` and
  :mod:`~scenaug.common.monitor.stats_history`: the terminal side (the summary
  table, the stats of a live run), which never import rerun.
"""
