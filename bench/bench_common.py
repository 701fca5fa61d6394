"""What the planner benchmarks share: the CasADi/IPOPT peer's arcs and options, and the writer
of a benchmark's section of docs/benchmarks.md.

The peer of every planner benchmark is the time-scaled NLP of the anchors (closed-form arcs,
θ ≥ 0, minimise Σθ subject to exact terminal constraints) in CasADi with IPOPT: the arcs are
``propagation.arc`` written in CasADi symbols, so IPOPT gets exact AD derivatives.
"""
from __future__ import annotations

#: IPOPT settings of every peer.  bound_relax_factor 0: by default IPOPT relaxes θ ≥ 0 to
#: θ ≥ −1e-8, so every optimum with a zero-length arc (most of them) came back with θ ≈ −1e-8
#: and failed a θ ≥ −1e-9 check.  tol 1e-8 is IPOPT's default; multipliers are not needed.
IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                 "ipopt.bound_relax_factor": 0.0, "ipopt.tol": 1e-8, "ipopt.max_iter": 200,
                 "calc_lam_p": False, "calc_lam_x": False}


def ipopt_options(overrides: dict | None = None) -> dict:
    """``IPOPT_OPTIONS`` with some replaced or added (keys as nlpsol takes them, e.g.
    ``{"ipopt.max_iter": 300}``)."""
    opts = dict(IPOPT_OPTIONS)
    opts.update(overrides or {})
    return opts


def sym_arc(ca, x, y, a, radius, turn, sign):
    """``propagation.arc`` in CasADi symbols: (x, y, α) after an arc of turn ``turn`` ≥ 0 [rad]
    in direction ``sign`` (±1, a number or a symbol) on ``radius``: the chord 2R sin(turn/2)
    along the mid-arc heading α + sign·turn/2 (no abs in the graph)."""
    chord = 2.0 * radius * ca.sin(0.5 * turn)
    mid = a + 0.5 * sign * turn
    return x + chord * ca.sin(mid), y - chord * ca.cos(mid), a + sign * turn


def write_section(path: str, body: str, begin: str, end: str) -> None:
    """Replace one benchmark's section (between ``begin`` and ``end`` markers) of the Markdown
    file ``path``; other sections are kept, a missing section is appended."""
    try:
        with open(path, encoding="utf-8") as f:
            old = f.read()
    except FileNotFoundError:
        old = "# Benchmarks\n\nRun by hand, on this project's 2-core machine; not part of the tests.\n"
    block = f"{begin}\n{body}\n{end}"
    if begin in old and end in old:
        new = old[:old.index(begin)] + block + old[old.index(end) + len(end):]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    with open(path, "w", encoding="utf-8") as f:
        f.write(new)
