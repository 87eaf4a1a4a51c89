"""The flight log: one MCAP file set per daemon run, opened in Foxglove, replayed exactly.

- :mod:`.writer`: :class:`~.writer.FlightLog`, the daemon's recorder (a writer thread,
  rotation, size bounds; a disk error disables it, never the loop);
- :mod:`.schemas` (channels), :mod:`.encode` and :mod:`.scene` (a tick as messages),
  :mod:`.files` (names, bounds);
- :mod:`.reader` (records, ticks, the exact inputs), :mod:`.replay`, :mod:`.flight`,
  :mod:`.summary` and :mod:`.plot`: ``apf-mav log replay|info|plot`` (:mod:`.cli`).

The daemon's side imports no plotting; ``plot`` draws with :mod:`apf_mav.sim.plot`.
"""
