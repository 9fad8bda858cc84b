"""The shared model: what every law computes from ``(q, q')`` alone, in one kernel.

Each law is written as if it computed everything itself (kinematics, ``S = [S1; J]``, the
drift terms, the QR of ``S``, the velocity terms of the Newton-Euler pass...), so the law
kernels of a package repeat most of each other's work: on the Panda more than half of every
law kernel is the same computation.  :func:`share` takes the law functions of a package and

1. merges their expression graphs (common-subexpression elimination over every law at once,
   so equal subexpressions become one node);
2. finds the *common model*: the nodes that depend on ``q`` and ``q'`` only and that every
   law needs;
3. returns one ``model`` function ``(q, qdot) -> model`` whose output is the common nodes
   that anything else consumes (the boundary of the common part, in the merged graph's
   topological order), and each law rebuilt with those nodes read from an input ``model``
   instead of computed.

Every operation of every law is kept as it was, on the same operands, so a law evaluated as
``law(model(q, qdot), ...)`` gives bitwise the results of the law as written
(``tests/test_sharing.py``).  The C wrapper evaluates the model once per control step and
hands it to the law that runs (``templates/api.c.j2``).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["share", "Shared", "MODEL_INPUTS"]

#: Inputs of the shared model kernel; its one output is ``model``.
MODEL_INPUTS = ("q", "qdot")

_IN, _OUT, _CONST = ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST
#: operations cheaper than passing their result through memory
_CHEAP = {ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_NEG, ca.OP_SQ, ca.OP_TWICE}
#: most cheap operations a law repeats to save passing one value
RECOMPUTE = 2


class Shared:
    """Result of :func:`share`.

    Attributes
    ----------
    model : casadi.Function
        ``model(q, qdot) -> model``, the boundary values of the common part.
    laws : dict of str to casadi.Function
        Each law with the input ``model`` inserted after ``qdot`` (its other inputs and its
        outputs as before).
    size : int
        Entries of ``model``.
    users : dict of str to casadi.Function
        The ``users`` of :func:`share`, each with the input ``model``.
    bases : dict of str to dict
        For a law that reads another law's outputs (input ``base``, after ``model``): that
        law (``"law"``), the entries of ``base`` (``"size"``) and where each of its outputs
        starts in ``base`` (``"offsets"``, by output name).
    """

    def __init__(self, model: ca.Function, laws: dict, size: int, bases: dict, users: dict):
        self.model, self.laws, self.size, self.bases, self.users = model, laws, size, bases, users


def share(functions: dict, shared_inputs: tuple = MODEL_INPUTS, users: dict | None = None,
          bases: bool = True) -> Shared:
    """Split the common ``(q, q')``-only part off the law functions ``{name: casadi.Function}``.

    Parameters
    ----------
    functions : dict of str to casadi.Function
        The laws (SX functions); inputs with the same name must have the same sparsity.
    shared_inputs : tuple of str
        The inputs the model may depend on.
    users : dict of str to casadi.Function, optional
        Other functions evaluated where the model is at hand (the laws' initial states, the
        wrapper's kernels): they read the values the model has anyway and compute the rest
        themselves; they do not change the model.  Returned in ``Shared.users``, each with
        the input ``model`` inserted after its last shared input (or first, without one).
    bases : bool
        Let a law whose graph holds another law's outputs read them (input ``base``).

    Returns
    -------
    Shared
    """
    users = dict(users or {})
    clash = sorted(set(users) & set(functions))
    if clash:
        raise ValueError(f"{clash} are both laws and users of the model")
    names = list(functions)
    everything = {**functions, **users}
    # one symbol per input name and shape, shared by the laws that have it (q and qdot by all)
    sym: dict[tuple, ca.SX] = {}

    def key(f, i):
        return f.name_in(i), f.sparsity_in(i).shape

    for f in everything.values():
        for i in range(f.n_in()):
            if key(f, i) not in sym:
                sym[key(f, i)] = ca.SX.sym(f.name_in(i), f.sparsity_in(i))
    order = list(sym)
    outs, owner = [], []
    for nm in everything:
        f = everything[nm]
        res = f.call({f.name_in(i): sym[key(f, i)] for i in range(f.n_in())})
        for k in f.name_out():
            outs.append(res[k])
            owner.append((nm, k))
    merged = ca.cse(outs)
    big = ca.Function("merged", [sym[k] for k in order], merged, {"live_variables": False})
    allowed = {i for i, (nm, _) in enumerate(order) if nm in shared_inputs}
    shared = {}
    for (nm, shape), v in sym.items():
        if nm in shared_inputs:
            if nm in shared:
                raise ValueError(f"the laws' inputs {nm!r} differ in shape")
            shared[nm] = v

    # the graph: producer of every work slot, its operands, and which laws reach it
    op, args, pure, const = {}, {}, {}, {}
    law_outputs: dict[str, list[int]] = {nm: [] for nm in everything}
    out_slots = []
    for k in range(big.n_instructions()):
        code = big.instruction_id(k)
        if code == _OUT:
            o, _ = big.instruction_output(k)
            w = big.instruction_input(k)[0]
            law_outputs[owner[o][0]].append(w)
            out_slots.append((k, o, w))
            continue
        w = big.instruction_output(k)[0]
        op[w] = code
        if code == _IN:
            args[w] = []
            pure[w] = big.instruction_input(k)[0] in allowed
        elif code == _CONST:
            args[w] = []
            pure[w] = True
            const[w] = big.instruction_constant(k)
        else:
            args[w] = list(big.instruction_input(k))
            pure[w] = all(pure[a] for a in args[w])
    reach = {}
    for nm in everything:
        seen, stack = set(), list(law_outputs[nm])
        while stack:
            w = stack.pop()
            if w in seen:
                continue
            seen.add(w)
            stack.extend(args[w])
        reach[nm] = seen
    computed = {w for w in op if op[w] not in (_IN, _CONST)}
    common = set.intersection(*[{w for w in reach[nm] if pure[w] and w in computed} for nm in names])
    # only the laws decide the boundary: the users' own nodes are not looked at
    in_laws = set.union(*[reach[nm] for nm in names])
    consumers: dict[int, set] = {}
    for w, a in args.items():
        if w in in_laws:
            for x in a:
                consumers.setdefault(x, set()).add(w)
    outputs_of = {w for nm in names for w in law_outputs[nm]}

    def boundary_of(part):
        return {w for w in part if w in outputs_of or any(c not in part for c in consumers.get(w, ()))}

    # a boundary value that a few cheap operations make from other boundary values, the inputs
    # or constants is recomputed by the laws: at most RECOMPUTE flops instead of a store and a load
    boundary = boundary_of(common)

    def cone(w, budget):
        """The cheap common nodes that recomputing ``w`` takes, down to boundary values, inputs and
        constants; None beyond ``budget`` operations."""
        need, stack = [], [w]
        while stack:
            v = stack.pop()
            if v in need:
                continue
            if op[v] not in _CHEAP:
                return None
            need.append(v)
            if len(need) > budget:
                return None
            stack += [a for a in args[v] if a in common and a not in boundary and op[a] not in (_CONST, _IN)]
        return need

    for w in sorted(boundary, reverse=True):
        if w in outputs_of:
            continue
        nodes = cone(w, RECOMPUTE)
        if nodes is not None:
            for v in nodes:
                common.discard(v)
            boundary = boundary_of(common)
    boundary = sorted(boundary)

    msym = ca.SX.sym("model", len(boundary))
    replace_model = {w: msym[i] for i, w in enumerate(boundary)}

    # a law whose graph holds every output of another law (ctc_desired: ctc's torque plus a
    # term) runs that law's kernel first and reads its outputs, the "base"
    out_of = {nm: [(k, o, w) for k, o, w in out_slots if owner[o][0] == nm] for nm in everything}
    base_of = {}
    for nm in (names if bases else ()):
        cands = [a for a in names if a != nm and out_of[a] and
                 all(w in reach[nm] or op[w] == _CONST for _, _, w in out_of[a])]
        if cands:
            base_of[nm] = max(cands, key=lambda a: (len(reach[a]), -names.index(a)))
    for nm in list(base_of):
        if base_of[nm] in base_of:      # one level: a base has no base of its own
            del base_of[nm]

    def rebuild(replace: dict):
        """SX value of every work slot, the slots of ``replace`` read from its symbols."""
        val = {}
        for k in range(big.n_instructions()):
            code = big.instruction_id(k)
            if code == _OUT:
                continue
            w = big.instruction_output(k)[0]
            if w in replace:
                val[w] = replace[w]
            elif code == _IN:
                i, j = big.instruction_input(k)
                val[w] = sym[order[i]].nz[j]
            elif code == _CONST:
                val[w] = ca.SX(const[w])
            elif len(args[w]) == 1:
                val[w] = ca.SX.unary(code, val[args[w][0]])
            else:
                val[w] = ca.SX.binary(code, val[args[w][0]], val[args[w][1]])
        return val

    plain = rebuild({})
    model = ca.Function("model", [shared[k] for k in shared_inputs],
                        [ca.vertcat(*[plain[w] for w in boundary]) if boundary else ca.SX(0, 1)],
                        list(shared_inputs), ["model"])
    laws, bases = {}, {}
    for nm in everything:
        f = everything[nm]
        replace = dict(replace_model)
        extra, extra_names = [], []
        if nm in base_of:
            a = base_of[nm]
            layout = [(k, o, big.instruction_output(k)[1], w) for k, o, w in out_of[a]]
            # the base's outputs, in its output order, entry by entry
            layout.sort(key=lambda t: (t[1], t[2]))
            bsym = ca.SX.sym("base", len(layout))
            for i, (_, _, _, w) in enumerate(layout):
                if op[w] not in (_CONST, _IN) and w not in replace:
                    replace[w] = bsym[i]
            offsets, pos = {}, 0
            for kname in functions[a].name_out():
                o = owner.index((a, kname))
                offsets[kname] = pos
                pos += merged[o].nnz()
            bases[nm] = {"law": a, "size": len(layout), "offsets": offsets}
            extra, extra_names = [bsym], ["base"]
        val = rebuild(replace)
        res = []
        for kname in f.name_out():
            o = owner.index((nm, kname))
            m = ca.SX(merged[o].sparsity())
            for k, oo, w in out_of[nm]:
                if oo == o:
                    m.nz[big.instruction_output(k)[1]] = val[w]
            res.append(m)
        ins = [sym[key(f, i)] for i in range(f.n_in())]
        in_names = list(f.name_in())
        pos = max([in_names.index(k) + 1 for k in shared_inputs if k in in_names] or [0])
        laws[nm] = ca.Function(f.name(), ins[:pos] + [msym] + extra + ins[pos:], res,
                               in_names[:pos] + ["model"] + extra_names + in_names[pos:], list(f.name_out()))
    return Shared(model, {nm: laws[nm] for nm in names}, len(boundary), bases,
                  {nm: laws[nm] for nm in users})
