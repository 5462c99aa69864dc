"""Each vehicle's client table: the addresses that get its telemetry, when each was last heard,
who is let in when the table is full, and who is forgotten for silence.

Any address that sends a valid message of a known type to a vehicle becomes one of its clients;
several at once are fine (a bridge, the gcs, MAVProxy). Times are the wall clock's
(``time.monotonic``), seconds.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

import numpy as np

from sitl.counters import VehicleCounters

# one logger for the whole link, so the sitl's log reads the same whichever module writes it
log = logging.getLogger("sitl.server")

#: A client not heard from for this long stops getting telemetry, seconds (wall clock).
CLIENT_EXPIRY_S = 60.0
#: At most this many clients per vehicle (a flood of spoofed sources cannot multiply traffic).
MAX_CLIENTS = 8
#: With every place taken, a new client takes the place of the one heard from least recently if
#: that one has been silent this long (seconds: several of a ground station's 1 Hz heartbeats);
#: otherwise the newcomer is refused. Short-lived tools come and go; live ones are never pushed out.
CLIENT_REPLACE_S = 5.0


class ClientTable:
    """The clients of every vehicle.

    Args:
        agent_ids: each vehicle's agent id, for the log.
        counters: each vehicle's counters, where a refused client is counted.

    Attributes:
        clients: per vehicle, each client's address and when it was last heard.
        has_clients: ``(N,)`` bool, which vehicles have any client.
    """

    def __init__(self, agent_ids: Sequence[int], counters: list[VehicleCounters]) -> None:
        n = len(agent_ids)
        self.agent_ids = list(agent_ids)
        self.counters = counters
        self.clients: list[dict[tuple, float]] = [{} for _ in range(n)]
        self.has_clients = np.zeros(n, dtype=bool)

    def admit(self, v: int, addr: tuple) -> bool:
        """Note that ``addr`` was heard by vehicle ``v`` now; False if it is refused (the table
        is full of clients heard within :data:`CLIENT_REPLACE_S`), and then not to be answered."""
        clients = self.clients[v]
        now = time.monotonic()
        agent_id = self.agent_ids[v]
        if addr not in clients:
            if len(clients) >= MAX_CLIENTS:
                quiet = min(clients, key=clients.__getitem__)
                if now - clients[quiet] < CLIENT_REPLACE_S:
                    # neither obeyed nor answered: an unanswered command would be worse
                    self.counters[v].refuse("too many clients")
                    if self.counters[v].refusals["too many clients"] == 1:
                        log.warning(
                            "vehicle %d: client %s:%s refused: %d clients heard within %.0f s",
                            agent_id,
                            addr[0],
                            addr[1],
                            MAX_CLIENTS,
                            CLIENT_REPLACE_S,
                        )
                    return False
                del clients[quiet]
                log.info("vehicle %d: client %s:%s replaced (silent)", agent_id, quiet[0], quiet[1])
            log.info("vehicle %d: new client %s:%s", agent_id, addr[0], addr[1])
        clients[addr] = now
        self.has_clients[v] = True
        return True

    def expire(self) -> None:
        """Forget every client silent for more than :data:`CLIENT_EXPIRY_S`."""
        now = time.monotonic()
        for v, clients in enumerate(self.clients):
            for addr in [a for a, t in clients.items() if now - t > CLIENT_EXPIRY_S]:
                del clients[addr]
                log.info("vehicle %d: client %s:%s expired", v + 1, addr[0], addr[1])
            self.has_clients[v] = bool(clients)
