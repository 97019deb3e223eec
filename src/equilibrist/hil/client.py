"""A controller against ``equilibrist hil`` in Python: the client on any operating system.

:func:`run_client` speaks the protocol of :mod:`equilibrist.hil.protocol` as the
exported ``hil_client.c`` does: it sends a hello (again every ``hello_every`` seconds
until the first sensor packet arrives), answers every sensor packet j with the voltage
packet j of its controller, and stops at the end-of-run packet.  The controller is
called once before the hello (and reset): a first call that compiles takes seconds,
and the real-time run does not wait.  The controller is any
runtime controller of the sampled loop (``reset(n, *, rng)``, ``__call__(t, y)``): the
Python twin of the exported C (:func:`equilibrist.export.c.controller_for_export`) or
the compiled C itself (:class:`equilibrist.export.compiled.CompiledController`).
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from . import protocol as wire

__all__ = ["ClientResult", "run_client"]


@dataclass(frozen=True)
class ClientResult:
    """What the client did.

    Attributes
    ----------
    answered
        Sensor packets answered with a voltage.
    ended
        Whether the server's end-of-run packet arrived (else the client timed out).
    last_seq
        The last sample answered (-1: none).
    """

    answered: int
    ended: bool
    last_seq: int


def run_client(
    address: tuple[str, int],
    controller: object,
    *,
    wait: float = 10.0,
    timeout: float = 2.0,
    hello_every: float = 0.2,
    seed: int = 0,
) -> ClientResult:
    """Run ``controller`` against the HIL server at ``address`` until the run ends.

    Parameters
    ----------
    address
        (host, port) of ``equilibrist hil``.
    controller
        A runtime controller whose outputs match the packets' payload (alpha, beta,
        phi' for angle estimates).
    wait
        Seconds to wait for the first sensor packet.
    timeout
        Seconds without a packet, once the run has started, after which the client
        gives up (the server's end packet was lost).
    hello_every
        Seconds between hellos until the run starts.
    seed
        Seed of the generator passed to ``controller.reset``.

    Raises
    ------
    ParameterError
        If no sensor packet arrives within ``wait`` seconds.
    """
    # one call before the hello: a first call that compiles or imports (seconds) would
    # otherwise miss the start of the real-time run and answer queued packets too late
    n_y = len(getattr(controller, "outputs", wire.ANGLE_FIELDS))
    controller.reset(1, rng=np.random.default_rng(seed))  # type: ignore[attr-defined]
    controller(0.0, np.zeros((1, n_y)))  # type: ignore[operator]
    controller.reset(1, rng=np.random.default_rng(seed))  # type: ignore[attr-defined]
    sock = socket.socket(
        socket.AF_INET6 if ":" in address[0] else socket.AF_INET, socket.SOCK_DGRAM
    )
    try:
        sock.connect(address)
        start = time.monotonic()
        started = False
        answered, last = 0, -1
        sock.settimeout(hello_every)
        while True:
            if not started:
                if time.monotonic() - start > wait:
                    raise ParameterError(
                        f"no sensor packet from {address[0]}:{address[1]} in {wait:g} s: is "
                        "`equilibrist hil` running there?",
                        field="address",
                    )
                sock.send(wire.pack_voltage(0, 0.0, hello=True))
            try:
                data = sock.recv(65536)
            except TimeoutError:
                if started:
                    return ClientResult(answered, False, last)
                continue
            except ConnectionRefusedError:  # nothing listens yet (ICMP port unreachable)
                time.sleep(hello_every)
                continue
            try:
                flags, seq, t, values = wire.unpack_sensor(data)
            except ValueError:
                continue
            if flags & wire.FLAG_END:
                return ClientResult(answered, True, last)
            if not started:
                started = True
                sock.settimeout(timeout)
            u = float(np.asarray(controller(t, np.array([values])))[0])  # type: ignore[operator]
            sock.send(wire.pack_voltage(seq, u))
            answered += 1
            last = seq
    finally:
        sock.close()
