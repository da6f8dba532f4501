"""One study over several processes: JAX's multi-controller runtime (``jax.distributed``).

A study started once per process (by a cluster's launcher — SLURM, Open MPI — or by hand with
``--coordinator HOST:PORT --num-processes N --process-id I``) runs as one: every process holds
the same EPHE states, each update's rollouts are split over the devices of *all* processes
(:func:`across_processes` around the update; :func:`mubot_jax.physics.rollout.batch_rewards`
then shards over the global device mesh and gathers the rewards back to every process), and every
process applies the same update to the same rewards, so the PRNG streams and the results are the
one-process run's.  Process 0 is the *writer*: it alone holds the folder lock, reads and writes
checkpoints (broadcasting what it read), and analyses the finished study on its own devices; the
others wait for it at a barrier.  docs/scaling.md has the recipes and the measured throughput.

Why per update and not whole searches per process: the searches of a NoA group are one batch of
S × M rollouts per update, so splitting the batch balances any number of devices to within one
rollout, with one gather of S × M rewards per update (a few kilobytes) as the only traffic; whole
searches per process would leave processes idle whenever S is not a multiple of their number, and
would need the states gathered for every checkpoint anyway.

Faults: the coordinator's heartbeat (:data:`HEARTBEAT_S`) ends the other processes when one dies,
instead of leaving them waiting on a collective; the writer's checkpoints are written before each
update as in one process, so rerunning the same launch resumes.

Nothing here runs on import, and a single process (the default) never touches the runtime.
"""

from __future__ import annotations

import contextlib
import hashlib
import os

#: seconds without a heartbeat after which the coordinator declares a process dead and ends the
#: others (JAX's default is 100 s; a study's collectives are seconds apart)
HEARTBEAT_S = 10
#: seconds every process waits for the others at start-up
INIT_TIMEOUT_S = 120

_ACROSS = [False]  # inside across_processes(): the batched rollouts use every process's devices


def cluster_size_from_environment() -> int:
    """The number of tasks a cluster launcher started, from its environment (SLURM, Open MPI,
    MPICH/PMI); 1 when none says more."""
    for var in ("SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE", "PMI_SIZE"):
        try:
            n = int(os.environ.get(var, "1"))
        except ValueError:
            continue
        if n > 1:
            return n
    return 1


def check_process_flags(coordinator: str | None, num_processes: int | None, process_id: int | None) -> None:
    """``ValueError`` in one line unless the three are given together (or none is) and the index
    is one of the processes.  Imports no JAX: the CLI checks its flags with it before JAX loads."""
    given = (coordinator, num_processes, process_id)
    if any(v is not None for v in given) and not all(v is not None for v in given):
        raise ValueError("--coordinator, --num-processes and --process-id go together (or none, under a cluster "
                         "launcher that sets them)")
    if num_processes is not None and not 0 <= process_id < num_processes:
        raise ValueError(f"--process-id must be in 0..{num_processes - 1}, got {process_id}")


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> bool:
    """Join (or start, as process 0) the multi-controller runtime; True when more than one process
    runs.  With no arguments it joins only when a cluster launcher started several tasks
    (:func:`cluster_size_from_environment`; JAX reads the rest from the launcher's environment).
    Must run before JAX creates a backend; uses CPU collectives (gloo) on CPU hosts."""
    import jax

    check_process_flags(coordinator, num_processes, process_id)
    if coordinator is None and cluster_size_from_environment() == 1:
        return False
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id,
                               initialization_timeout=INIT_TIMEOUT_S, heartbeat_timeout_seconds=HEARTBEAT_S)
    return jax.process_count() > 1


def process_count() -> int:
    import jax

    return jax.process_count()


def process_index() -> int:
    import jax

    return jax.process_index()


def is_writer() -> bool:
    """True on the process that writes the results folder (process 0; the only one by default)."""
    return process_index() == 0


@contextlib.contextmanager
def across_processes():
    """Within the block, batched rollouts use the devices of every process (each process must make
    the same calls with the same values, as the study's update loop does)."""
    previous = _ACROSS[0]
    _ACROSS[0] = process_count() > 1
    try:
        yield
    finally:
        _ACROSS[0] = previous


def spans_processes() -> bool:
    """True inside :func:`across_processes` with more than one process."""
    return _ACROSS[0]


def broadcast(tree):
    """``tree`` (NumPy/JAX arrays) as process 0 holds it, on every process (identity with one)."""
    if process_count() == 1:
        return tree
    import jax
    import numpy as np
    from jax.experimental import multihost_utils

    return jax.tree_util.tree_map(np.asarray, multihost_utils.broadcast_one_to_all(tree))


def gather(x):
    """A batch sharded over every process's devices as one NumPy array on every process."""
    import numpy as np
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


#: bytes of a message :func:`writer_outcome` carries from process 0 to the others
_MESSAGE_BYTES = 2048


def writer_outcome(error: BaseException | None):
    """Make every process share process 0's outcome of a step only it runs (the folder's checks):
    on process 0 pass the exception it raised (or None); every process then raises a
    ``ValueError`` with process 0's message, or returns.  One process: re-raises ``error``."""
    if process_count() == 1:
        if error is not None:
            raise error
        return
    import numpy as np

    buf = np.zeros(_MESSAGE_BYTES, np.uint8)
    if is_writer() and error is not None:
        text = (str(error) or type(error).__name__).encode()[:_MESSAGE_BYTES - 1]
        buf[:len(text)] = np.frombuffer(text, np.uint8)
        buf[-1] = 1
    buf = broadcast(buf)
    if buf[-1]:
        if is_writer():
            raise error
        raise ValueError(bytes(buf[:-1]).rstrip(b"\0").decode(errors="replace"))


def check_same_settings(what: str, text: str) -> None:
    """Every process must run the same ``what`` (``text``: its canonical form, e.g. the settings'
    JSON): a mismatch raises one ``ValueError`` line naming the first process that differs."""
    if process_count() == 1:
        return
    import jax
    import numpy as np
    from jax.experimental import multihost_utils

    digest = np.frombuffer(hashlib.sha256(text.encode()).digest(), np.uint8)
    every = np.asarray(multihost_utils.process_allgather(digest)).reshape(jax.process_count(), -1)
    odd = [i for i in range(len(every)) if not np.array_equal(every[i], every[0])]
    if odd:
        raise ValueError(f"process {odd[0]} runs other {what} than process 0 (of {len(every)} processes); start every "
                         "process with the same command")


def barrier(name: str) -> None:
    """Wait until every process reaches this point (no-op with one process)."""
    if process_count() == 1:
        return
    from jax.experimental import multihost_utils

    multihost_utils.sync_global_devices(name)
