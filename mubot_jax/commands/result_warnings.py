"""The closing warnings of the studies (``sweep``, ``explore``): results left without a valid
value, and searches that met diverging rollouts."""

from __future__ import annotations

import sys


def diverged_warning(diverged: dict, what: str, of: int, searched: int, dt: float, no_result=()) -> str | None:
    """The one-line warning for searches that met non-finite rewards, or None when none did.

    ``diverged``: name → non-finite rewards (``run_sweep``'s / ``run_explore``'s ``"diverged"``);
    ``what``: "cases" or "points", ``of`` how many there are; ``searched``: rollouts per case or
    point (repeats × updates × rollouts); ``no_result``: the names left without a valid result,
    marked in the list.  EPHE drops a non-finite reward from its ranking, so such a search was
    steered away from part of the gait space rather than stopped: the user must hear it.
    """
    if not diverged:
        return None
    names = sorted(diverged, key=lambda k: (-diverged[k], k))
    lost = set(no_result)

    def entry(k):
        return f"{k} ({diverged[k]} of {searched}{', no valid result' if k in lost else ''})"

    shown = ", ".join(entry(k) for k in names[:4]) + (f", and {len(names) - 4} more" if len(names) > 4 else "")
    return (f"warning: {sum(diverged.values())} rollouts diverged (non-finite reward) in {len(names)} of {of} "
            f"{what}: {shown}. EPHE ranks only finite rewards, so those searches covered part of the gait "
            f"space. At dt={dt * 1e3:g} ms the cause is usually the RK4 stability limit (HM-1's light caudal "
            f"fin: about 5 ms, docs/convergence.md); a smaller --dt or a lower --amplitude-max avoids it")


def print_result_warnings(res: dict, what: str, of: int, settings) -> None:
    """The closing warnings of ``sweep`` and ``explore`` on stderr: the names left without a valid
    result that did not diverge, then :func:`diverged_warning` (which names the others)."""
    quiet = [m for m in res["no_result"] if m not in res["diverged"]]
    if quiet:
        print(f"warning: {len(quiet)} of {of} {what} have no valid result: {', '.join(quiet)}", file=sys.stderr)
    p = settings.protocol
    line = diverged_warning(res["diverged"], what, of, p.repeats * p.updates * p.rollouts, p.dt, res["no_result"])
    if line:
        print(line, file=sys.stderr)


def print_other_process_done(command: str, out) -> int:
    """The closing line of a process other than the writer in a multi-process study (exit 0)."""
    from .. import distributed

    print(f"{command}: process {distributed.process_index()} of {distributed.process_count()} done; "
          f"process 0 wrote the results to {out}")
    return 0
