"""Hardware-in-the-loop: the simulated robot in real time over UDP.

* :mod:`equilibrist.hil.protocol` - the datagrams (sensor packets out, voltage packets
  in), fixed-size and little-endian;
* :mod:`equilibrist.hil.server` - :func:`~equilibrist.hil.server.serve`, the robot paced
  by the wall clock and integrated by the compiled stepping core.

``equilibrist hil`` is the command; ``equilibrist export-c`` writes a C client
(``hil_client.c``) for it.  See docs/hil.md.
"""

__all__: list[str] = []
