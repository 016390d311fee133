"""Communication faults on the links a follower receives its neighbours' values over.

A *link* (i, j) is a nonzero entry w_ij, j != i, of the follower law's coupling matrix W
(Omega_hat for eq. follower1, Omega_bar otherwise): follower i uses agent j's packet. At every
planner step k each agent sends its packet P_j(t_k) (eta_j and y_j under the observer laws
follower and follower1, x_j under rea). Over each link independently the packet is lost with
probability ``packet_loss``; a packet that gets through arrives ``delay`` steps after it was
sent. The follower holds the newest packet it has received (before the first arrival: the
packets exchanged at the start, P_j(t_0)).

The planner sees the error of what follower i received, e_ij = P_j(received) - P_j(t_k),
sampled at the step and held over it, like the measurement noise: its coupling sum_j w_ij Z_j
becomes sum_j w_ij Z_j + sum_j w_ij e_ij. A packet that arrives at once and fresh has e_ij = 0,
so the follower then uses its neighbour's own value, as without faults.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CommChannel"]


class CommChannel:
    """Links of W (nf, n) (agents in the planner's internal order, follower a's own column nl + a).

    Args:
        W: the coupling matrix (dense).
        nl: number of leaders (the first nl columns).
        packet_loss: probability in [0, 1) that a link loses a step's packet.
        delay: steps between sending and arrival (>= 0).
        rng: generator of the losses (its own stream: the noise draws do not move).
        initial: (n, size) the packets exchanged at the start.
    """

    def __init__(
        self, W: np.ndarray, nl: int, packet_loss: float, delay: int, rng: np.random.Generator, initial: np.ndarray
    ):
        W = np.asarray(W, dtype=float)
        nf = W.shape[0]
        own = np.zeros_like(W, dtype=bool)
        own[np.arange(nf), nl + np.arange(nf)] = True
        self.dst, self.src = np.nonzero((W != 0) & ~own)  # link e: follower dst[e] receives agent src[e]
        self.w = W[self.dst, self.src]
        self.nf, self.p, self.delay, self.rng = nf, float(packet_loss), int(delay), rng
        initial = np.asarray(initial, dtype=float)
        self.held = initial[self.src].copy()  # (E, size) what each link's receiver holds
        self.ring = np.repeat(initial[None], self.delay + 1, axis=0)  # packets in flight, by send step
        self.sent_step = np.zeros(len(self.src), dtype=np.int64)  # send step of each held packet
        self.k = 0
        self.sent = self.lost = 0
        self.max_age = 0  # steps, oldest value a follower used

    @property
    def links(self) -> int:
        return len(self.src)

    def step(self, packets: np.ndarray) -> np.ndarray:
        """Send step k's packets (n, size); returns the followers' coupling corrections
        sum_j w_ij e_ij (nf, size) to hold over the step."""
        k, d = self.k, self.delay
        self.ring[k % (d + 1)] = packets
        if k >= d:  # the packets sent at step k - d arrive
            got = self.rng.random(self.links) >= self.p if self.p > 0 else np.ones(self.links, dtype=bool)
            self.held[got] = self.ring[(k - d) % (d + 1)][self.src[got]]
            self.sent_step[got] = k - d
            self.sent += self.links
            self.lost += int(self.links - got.sum())
        if self.links:
            self.max_age = max(self.max_age, int(k - self.sent_step.min()))
        self.k += 1
        err = self.held - packets[self.src]
        out = np.zeros((self.nf, packets.shape[1]))
        np.add.at(out, self.dst, self.w[:, None] * err)
        return out

    def stats(self) -> dict:
        """What the channel did: links, packets sent and lost over them, the oldest value used (steps)."""
        return {
            "links": self.links,
            "packets": self.sent,
            "lost": self.lost,
            "lost_fraction": self.lost / self.sent if self.sent else 0.0,
            "max_age_steps": self.max_age,
        }
