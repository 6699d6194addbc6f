"""The forward evaluations of a tune through one compiled flight: members flown in chunks of one
size, the last chunk padded by repeating its last member (the padding's metrics dropped).

XLA compiles a function once per argument shape, and the rollout of a noise-aware tune compiles
in about 20 s on the 2-core machine. Before, the robust tune compiled it once for the 16-member
validation split, again for the 128-member training and 160-member test splits of its final
evaluation, and again for the 256-member chunks of its certificate. With one chunk size
(``size_for``: the training split's), the validation, the final evaluation of every split, the
detector stage's selection draws and the certificate share one compile wherever their
scenarios have the same structure (fault entries per member, sensing on or off). A padded
chunk costs little more than a small one: below 256 members a step is dispatch-bound
(docs/robust_tuning.md, "Ensembles as large as the job needs"). Costs are computed from the
members' metrics after the flight, so that no cost weight is part of the compiled flight.
Members sharded over several processes fly each split in one call (their slices live apart), so
a multi-process tune compiles the flight once per split size, as before.
"""

from __future__ import annotations

import jax
import numpy as np

from hexajax import sharding
from hexajax.rollout import ensemble_rollout

CHUNK_MAX = 256  # members per call: memory, and the time to the next interrupt check
# Below this a call is dispatch-bound (a 64-member step costs 1.16x a 20-member one,
# docs/robust_tuning.md): a smaller training split still flies 64-member chunks, so that its
# certificate's 608 members take 10 calls, not 31; but never more than the largest evaluation
# of the tune flies (a 4-member smoke tune padded to 64 flew 16 times the members it asked for).
CHUNK_MIN = 64


@jax.jit
def _fly(controller, vehicle, scenario, keys):
    return ensemble_rollout(vehicle, controller, scenario, keys, batched=("key", "scenario"))


def size_for(members: int, largest: int = CHUNK_MAX) -> int:
    """The chunk of a tune whose training split has ``members`` and whose largest evaluation
    (a split, the certificate) flies ``largest``: the training split in one call, at least
    CHUNK_MIN members unless no evaluation flies that many, at most CHUNK_MAX; a multiple of the
    devices the members are spread over."""
    devices = sharding.member_devices()
    floor = min(CHUNK_MIN, max(largest, members))
    return -(-min(max(members, floor), CHUNK_MAX) // devices) * devices


def fly(controller, vehicle, scenario, keys, chunk: int = 0):
    """Metrics (host NumPy) of every member of the stacked ``scenario`` and its (n, 2)
    ``keys``, flown with ``controller`` in calls of ``chunk`` members (0: all in one call).
    Members sharded over several processes fly in one call (their slices live apart)."""
    from hexajax import interrupt

    n = int(np.shape(keys)[0])
    if not chunk or chunk == n or sharding.member_devices() > 1:
        return sharding.gather(_fly(controller, vehicle, scenario, keys))
    parts = []
    for start in range(0, n, chunk):
        interrupt.check()  # a long evaluation stays interruptible
        index = np.minimum(np.arange(start, start + chunk), n - 1)  # the last member repeated
        flown = sharding.gather(_fly(controller, vehicle, *_take((scenario, keys), index)))
        parts.append(_take(flown, np.arange(min(chunk, n - start))))
    return jax.tree.map(lambda *xs: np.concatenate(xs), *parts)


def _take(tree, index):
    return jax.tree.map(lambda x: np.asarray(x)[index], tree)
