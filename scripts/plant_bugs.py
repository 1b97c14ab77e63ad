"""Plant realistic bugs one at a time in a copy of the project and run the tests
that claim to catch them: the suite's mutation score (docs/reliability.md).

    .venv/bin/python scripts/plant_bugs.py                 # every bug, one line each, then the score
    .venv/bin/python scripts/plant_bugs.py --list          # the bugs and the test files they run
    .venv/bin/python scripts/plant_bugs.py --only native-step sticky-ties

Each bug is one exact text replacement in one file of a fresh copy of the
working tree (tracked and untracked files git does not ignore). The copy's
tests run with ``pytest -x`` against the copy's own package (the native
engine is rebuilt from the planted sources, in a cache beside the copies).
A bug is caught when a test fails; a bug whose replacement no longer matches
the source, or whose planted kernel does not compile, is reported as stale, not run.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = "granjax/granular/native/granular_core.h"
GRANULAR_TESTS = ("tests/test_granular.py", "tests/test_native.py", "tests/test_stress.py")
ISLANDS = "granjax/granular/native/island_core.h"
TREE = "granjax/granular/native/island_tree.h"
GHOST_TESTS = ("tests/test_island_tree.py", "tests/test_ghost.py")


@dataclasses.dataclass(frozen=True)
class Bug:
    """Replace ``old`` by ``new`` in ``file`` (each text once; tuples: several
    replacements that make one bug) and run ``tests``."""

    name: str
    file: str
    old: str | tuple
    new: str | tuple
    tests: tuple
    what: str

    def replacements(self):
        olds = (self.old,) if isinstance(self.old, str) else self.old
        news = (self.new,) if isinstance(self.new, str) else self.new
        return zip(olds, news)


BUGS = [
    Bug("native-step", CORE, "r = u < law->delta ? 1.0 : law->r0;", "r = u <= law->delta ? 1.0 : law->r0;",
        GRANULAR_TESTS, "native sigma = inf step: v_rel = delta counted as elastic"),
    Bug("native-saturation", CORE, "pow(y, 1.0 / law->sigma)", "pow(y, law->sigma)", GRANULAR_TESTS,
        "native saturation speed with exponent sigma instead of 1/sigma (r = r0 too early for sigma < 1)"),
    Bug("native-wrap-prediction", CORE, "        t_left = gj_predict(&p[left], a, &result.contacts);",
        "        t_left = k > 0 ? gj_predict(&p[left], a, &result.contacts)\n"
        "                       : where[left] >= 0 ? heap.node[where[left]].key : INFINITY;", GRANULAR_TESTS,
        "native: the wrap pair (N-1, 0) is not predicted again after pair 0 collides"),
    Bug("box-clip", "granjax/observables.py", "    box = jnp.clip(box, 0, boxes - 1)\n", "",
        ("tests/test_observables.py", "tests/test_properties.py"),
        "box index not clipped: x just below L lands in box M (the next realization's box 0)"),
    Bug("sticky-ties", "granjax/sticky.py",
        ("chain=(y >= _next(y, y[:, 0] + length)) | bonds", "chain = valid & (mean >= _next(mean"),
        ("chain=(y > _next(y, y[:, 0] + length)) | bonds", "chain = valid & (mean > _next(mean"),
        ("tests/test_sticky.py", "tests/test_properties.py"),
        "sticky: particles meeting exactly at the output time are not merged"),
    Bug("s-rhorho-replacement", "granjax/observables.py", "extrapolated = 2 * c[:, 1] - c[:, 2]",
        "extrapolated = c[:, 1]", ("tests/test_observables.py",), "S_rhorho: C(0) replaced by C(1)"),
    Bug("jax-step", "granjax/restitution.py", "return jnp.where(u < self.delta, 1.0, self.r0)",
        "return jnp.where(u <= self.delta, 1.0, self.r0)", ("tests/test_granular.py",),
        "jax sigma = inf step: v_rel = delta counted as elastic"),
    Bug("native-patience", CORE, "if ((contact || fast) && w->strikes >= guard->patience) return",
        "if ((contact || fast) && w->strikes > guard->patience) return", GRANULAR_TESTS,
        "native guard stops one window late"),
    Bug("jax-patience", "granjax/granular/_jax.py", "(stalled | (flagged & (strikes >= patience)))",
        "(stalled | (flagged & (strikes > patience)))", ("tests/test_granular.py",),
        "jax guard stops one window late"),
    Bug("native-stall-rule", CORE, "w->stalls = elapsed == 0.0 ? w->stalls + 1 : 0;",
        "w->stalls = elapsed < 0.0 ? w->stalls + 1 : 0;", GRANULAR_TESTS,
        "native guard: a window without clock advance is no longer counted as stalled"),
    Bug("guard-by-gas", "granjax/restitution.py", "delta == 0.0 and not elastic", "delta >= 0.0 and not elastic",
        ("tests/test_granular.py",), "every gas gets the short patiences of a gas that can collapse"),
    Bug("native-stall-off", "granjax/granular/native/granular_ffi.cc",
        "stall < 0x1p62 ? static_cast<int64_t>(stall) : INT64_MAX", "static_cast<int64_t>(stall)", GRANULAR_TESTS,
        "native: stall_patience = inf no longer switches the stall rule off"),
    Bug("native-contact-count", CORE, "if (gap <= 0) ++*contacts;", "if (gap < 0) ++*contacts;", GRANULAR_TESTS,
        "native: a prediction at gap exactly 0 is not counted as a contact"),
    Bug("jax-contact-share", "granjax/granular/_jax.py", "(window_contacts > max_share * window_collisions)",
        "(window_contacts >= max_share * window_collisions)", ("tests/test_granular.py",),
        "jax guard: a contact share at the threshold is flagged"),
    Bug("native-power-rule", CORE, "if (sigma >= 1 && sigma <= 64 && sigma == floor(sigma)) return (int)sigma;",
        "if (sigma >= 1 && sigma <= 4 && sigma == floor(sigma)) return (int)sigma;", GRANULAR_TESTS,
        "native: integer sigma above 4 goes through pow, unlike the reference and the JAX engine"),
    Bug("native-root-reuse", CORE, "if (where[left] < 0 && t_left < INFINITY) {", "if (t_left < INFINITY) {",
        GRANULAR_TESTS, "native: the root slot is reused by a neighbour pair that is already in the heap"),
    Bug("native-elastic-velocity", CORE, "    if (u < law->elastic_velocity)", "    if (u < 0.5 * law->elastic_velocity)",
        GRANULAR_TESTS + ("tests/test_properties.py",), "native: collisions are elastic below half the elastic velocity"),
    Bug("native-tc-rule", CORE, "when - last[j] < law->tc_time", "when - last[j] < 0.5 * law->tc_time",
        GRANULAR_TESTS + ("tests/test_properties.py",),
        "native TC model: the right particle's memory lasts half of t_c"),
    Bug("native-stale-root", CORE,
        "    h->where[h->node[0].id] = -1;\n    h->node[0].key = key;", "    h->node[0].key = key;", GRANULAR_TESTS,
        "native: the collided pair keeps its heap position when a neighbour pair takes the root slot over"),
    Bug("native-order-clamp", CORE, "run = at < run ? run : at;",
        "run = at;", GRANULAR_TESTS + ("tests/test_properties.py",),
        "native: the final positions are not kept in order"),
    Bug("ghost-wrap-merge", ISLANDS, "    if (w->wrap == a) w->wrap = keep == a ? a : K->prev; /* merged across the wrap */",
        "    if (w->wrap == a) w->wrap = keep;", GHOST_TESTS,
        "ghost: after a merge across the ring's wrap the wrap stays with the union even when a moved into b"),
    Bug("ghost-crossings", TREE, "return q->total - it_ranks_below(q, rank + 1);",
        "return q->total - it_ranks_below(q, rank);", GHOST_TESTS,
        "ghost: a ghost leaving from the right end counts a crossing with itself"),
    Bug("ghost-span", ISLANDS, "    return it_max(ig_vmax(I), v) - it_min(ig_vmin(I), v) < w->threshold;",
        "    return ig_vmax(I) - ig_vmin(I) < w->threshold;", GHOST_TESTS,
        "ghost: an island's velocity span ignores the ghost that arrives, so islands can span delta or more"),
    Bug("tree-span-walk", TREE,
        "if (!sides && node->due == before.due && node->vmin == before.vmin && node->vmax == before.vmax) return;",
        "if (!sides && node->due == before.due) return;", GHOST_TESTS,
        "tournament: the walk up stops where ends and certificates stay, leaving the ancestors' velocity span stale"),
    Bug("ghost-trail-certificate", TREE, "    it_update(t, g, (t->cap + slot) / 2, s, 3, 0, slot);",
        "    it_update(t, g, (t->cap + slot) / 2, s, 2, 0, slot);", GHOST_TESTS,
        "tournament: a ghost that joins or changes its line is compared for the leading end only, not the trailing"),
    Bug("tree-changed-line", TREE, "(node->end[1] != before.end[1] || node->end[1] == slot) << 1;",
        "(node->end[1] != before.end[1]) << 1;", GHOST_TESTS,
        "tournament: a leading ghost whose line changes in its slot is not compared again above the first node"),
    Bug("compact-ranks-order", ISLANDS, "I->rank[c] = it_ranks_below(&I->ranks, I->rank[c]);",
        "I->rank[c] = c;", GHOST_TESTS,
        "rank compaction numbers the members by slot, not in their rank order: crossings are miscounted"),
    Bug("hole-marker", ISLANDS, "    I->v[c] = NAN, I->rank[c] = I->hole, I->hole = c, --I->count;",
        "    I->rank[c] = I->hole, I->hole = c, --I->count;", GHOST_TESTS,
        "a ghost that leaves its slot is not marked gone: merges, rank compaction and the final sort still see it"),
    Bug("tree-double-layout", TREE, "    for (width = cap; width >= 1; width /= 2) /* depth by depth from the leaves, each to its new place */",
        "    for (width = 1; width <= cap; width *= 2) /* depth by depth from the leaves, each to its new place */", GHOST_TESTS,
        "tournament: a full tree moves its depths to their new places from the root down, overwriting the ones below"),
    Bug("ranks-cover-counts", TREE, "    for (i = q->size; i >= 1; --i) /* the old sums back to a count per rank */",
        "    for (i = 1; i <= q->size; ++i) /* the old sums back to a count per rank */", GHOST_TESTS,
        "rank counter: a counter that grows turns its sums back into counts in the wrong order, so counts are lost"),
    Bug("ghost-comoving-order", TREE,
        "    if (xa < xb) return comoving && g.rank[a] > g.rank[b];\n    if (xa > xb) return !comoving || g.rank[a] > g.rank[b];",
        "    if (xa < xb) return 0;\n    if (xa > xb) return 1;", GHOST_TESTS,
        "ghost: comoving co-members are ordered by position, so a rounding split across the wrap reads as a crossing"),
    Bug("ghost-twin-handover", TREE, "return comoving ? g.rank[a] > g.rank[b] : g.v[a] > g.v[b];",
        "return comoving ? a > b : g.v[a] > g.v[b];", GHOST_TESTS,
        "tournament: coincident comoving copies are ordered by slot, not rank, so the lead goes to the wrong copy"),
    Bug("checkpoint-checksum", "granjax/checkpoint.py",
        'if "sha256" in meta and meta["sha256"] != digest(arrays):',
        'if "sha256" in meta and meta["sha256"] != digest(arrays) and False:', ("tests/test_reliability.py",),
        "checkpoint files are not checked against their checksums"),
    Bug("checkpoint-missing-unit", "granjax/checkpoint.py", "start = missing // times * times",
        "start = missing", ("tests/test_reliability.py", "tests/test_resume.py"),
        "a missing unit file resumes mid-chunk from the wrong state"),
    Bug("lock-liveness", "granjax/locks.py", "if locked is False or (", "if (", ("tests/test_reliability.py",),
        "a lock held by a live run is taken over"),
    Bug("memory-estimate", "granjax/granular/_jax.py", "JAX_ENGINE_BYTES_PER_PARTICLE = 80",
        "JAX_ENGINE_BYTES_PER_PARTICLE = 8", ("tests/test_reliability.py",),
        "the JAX engine's work space is underestimated"),
    Bug("write-error", "granjax/dataset.py", "        if failure is not None:\n            raise failure from error\n",
        "", ("tests/test_reliability.py", "tests/test_dataset.py"),
        "a failed write surfaces as the library's raw error"),
    Bug("input-file-shapes", "granjax/cli/common.py", "    if x.ndim != 2 or v.ndim != 2:",
        "    if False:", ("tests/test_reliability.py", "tests/test_cli.py"),
        "an input file with one-dimensional x and v is accepted"),
    # Review set: places the bugs above do not touch (cluster runs, resume, chunking, merge, the island engine's
    # switch, sort and inversion count, r0 != 0.5, and the equality boundary of every threshold).
    Bug("review-cluster-resume-store", "granjax/distributed.py",
        "for j, measured in enumerate(saved.units):\n"
        "                self.plan.store(self.results, c * len(self.times) + j, measured)",
        "for j, measured in enumerate(saved.units):\n                self.plan.store(self.results, j, measured)",
        ("tests/test_distributed.py",), "cluster resume: every chunk's saved units are stored into chunk 0's rows"),
    Bug("review-cluster-finished-resume", "granjax/distributed.py",
        "            for run in runs:\n                if run.finished:\n"
        "                    run.finish(0.0, cluster)\n",
        "", ("tests/test_distributed.py",),
        "cluster resume of a checkpoint that holds every unit never writes its dataset"),
    Bug("review-host-share", "granjax/distributed.py",
        'slots = sum(int(info["nthreads"]) for info in workers if info["host"] == worker.ip)',
        'slots = sum(int(info["nthreads"]) for info in workers)', ("tests/test_distributed.py",),
        "a worker's engine threads are its host's cores over the task slots of the whole cluster, not of its host"),
    Bug("review-hash-times", "granjax/_plan.py", "arrays = (state.position, state.velocity, state.time)",
        "arrays = (state.position, state.velocity)", ("tests/test_resume.py", "tests/test_simulate.py"),
        "the initial-state hash ignores the initial times: a checkpoint resumes from a state at another time"),
    Bug("review-chunk-count", "granjax/_plan.py", "return -(-self.state.realizations // self.chunk)",
        "return self.state.realizations // self.chunk", ("tests/test_simulate.py", "tests/test_resume.py"),
        "a last, partial realization chunk is never run (its rows stay zero)"),
    Bug("review-collapse-index", "granjax/_plan.py",
        "realization = work.first_realization + rows.start + error.realization",
        "realization = work.first_realization + error.realization",
        ("tests/test_simulate.py", "tests/test_resume.py"),
        "a collapse names the realization's index within its chunk, not the global one"),
    Bug("review-resume-counts", "granjax/simulate.py",
        "current, counts = chunk.state(plan.state.length), chunk.collisions",
        "current, counts = chunk.state(plan.state.length), np.zeros(rows.stop - rows.start, np.int64)",
        ("tests/test_resume.py",), "resume mid-chunk restarts the cumulative collision counts at zero"),
    Bug("review-resume-wall-time", "granjax/simulate.py", "return results, previous + _clock.perf_counter() - started",
        "return results, _clock.perf_counter() - started", ("tests/test_resume.py",),
        "a resumed run's wall_time_s leaves out the time before the interruption"),
    Bug("review-merge-order", "granjax/dataset.py", "everything = sorted(owner)", "everything = list(owner)",
        ("tests/test_dataset.py", "tests/test_distributed.py"),
        "merge: blocks given out of order give the wrong first_realization and miss or invent gaps"),
    Bug("review-merge-count", "granjax/dataset.py", "realizations=np.int64(len(everything))",
        "realizations=np.int64(everything[-1] - everything[0] + 1)",
        ("tests/test_dataset.py", "tests/test_distributed.py"),
        "merge with allowed gaps: realizations counts the span, gaps included"),
    Bug("review-merge-resumed", "granjax/dataset.py",
        'resumed="true" if any(ds.attrs.get("resumed") == "true" for ds in datasets) else "false"',
        'resumed="true" if all(ds.attrs.get("resumed") == "true" for ds in datasets) else "false"',
        ("tests/test_dataset.py", "tests/test_distributed.py"),
        "merge: resumed is true only when every block was resumed"),
    Bug("review-merge-block-attrs", "granjax/dataset.py", '"cluster", "realization_chunk", "threads",',
        '"cluster", "threads",', ("tests/test_dataset.py", "tests/test_distributed.py"),
        "merge refuses blocks that ran with different realization chunks"),
    Bug("review-switch-remainder", ISLANDS, "part = ig_evolve(n, length, x, v, stop - done, law);",
        "part = ig_evolve(n, length, x, v, stop, law);", GHOST_TESTS,
        "switch: the island loop runs the whole interval again after the ordered loop's part"),
    Bug("review-switch-measure", ISLANDS, "weighted += (double)(end - i) * (double)(end - i);",
        "weighted += (double)(end - i);", GHOST_TESTS,
        "switch: the mean island size is not particle-weighted (always 1), so the island loop never takes over"),
    Bug("review-island-sort", ISLANDS,
        "tmp[k++] = it_ahead(g, idx[a], at[idx[a]], idx[b], at[idx[b]]) ? idx[b++] : idx[a++];",
        "tmp[k++] = at[idx[a]] > at[idx[b]] ? idx[b++] : idx[a++];", GHOST_TESTS,
        "island final sort by position alone: ties (and rounding splits of comoving ghosts) keep slot order"),
    Bug("review-island-inversions", ISLANDS, "if (r[b] < r[a]) count += mid - a, tmp[k++] = r[b++];",
        "if (r[b] < r[a]) ++count, tmp[k++] = r[b++];", GHOST_TESTS,
        "island inversion count adds one per merge step, not the left members an element passes"),
    Bug("review-ring-of-one-crossings", ISLANDS, "ig_crossed(A, rb, -1) - (ra < rb); /* their own pair once */",
        "ig_crossed(A, rb, -1) - 1; /* their own pair once */", GHOST_TESTS,
        "island boundary on a ring of one island: the colliding pair is subtracted even where no crossing counted it"),
    Bug("review-island-restitution-r0", ISLANDS, "keep = (1.0 - r) / 2, give = (1.0 + r) / 2;",
        "keep = r / 2, give = 1.0 - r / 2;", GHOST_TESTS,
        "island boundary collision shares momentum as r/2, 1 - r/2: right only at r0 = 0.5"),
    Bug("review-native-r0", CORE,
        "r = (1.0 - law->r0) * gj_exp(-gj_power(u / law->delta, law->sigma, steps)) + law->r0;",
        "r = law->r0 * gj_exp(-gj_power(u / law->delta, law->sigma, steps)) + law->r0;", GRANULAR_TESTS,
        "native finite sigma: (1 - r0) written as r0, right only at r0 = 0.5"),
    Bug("review-island-boundary-equal", ISLANDS, "const double r = gj_coefficient(w->law, w->saturation, w->steps, va - vb);",
        "const double r = fabs(va - vb) <= w->threshold ? 1.0 : gj_coefficient(w->law, w->saturation, w->steps, va - vb);",
        GHOST_TESTS, "island boundary collision at |v_rel| = T is elastic"),
    Bug("review-island-span-equal", ISLANDS, "for (; end < n && fmax(hi, v[end]) - fmin(lo, v[end]) < threshold; ++end)",
        "for (; end < n && fmax(hi, v[end]) - fmin(lo, v[end]) <= threshold; ++end)", GHOST_TESTS,
        "initial greedy islands may span exactly T, so their members collide elastically at |v_rel| = T"),
    Bug("island-tolerance-speed", ISLANDS,
        "for (tries = 0; tries < 64 && gj_coefficient(law, saturation, steps, u) != 1.0; ++tries) u *= 1.0 - 1e-9;",
        "u *= 1.0 + 1e-6, tries = 0;", GHOST_TESTS,
        "islands under an elastic tolerance span up to a speed where r < 1"),
    Bug("island-elastic-velocity", ISLANDS, "double below = fmax(law->elastic_velocity, 0.0);",
        "double below = fmax(2.0 * law->elastic_velocity, 0.0);", GHOST_TESTS,
        "islands under an elastic velocity span up to twice it"),
    Bug("review-jax-elastic-velocity-equal", "granjax/restitution.py",
        "r = jnp.where(jnp.abs(v_rel) < self.elastic_velocity, 1.0, r)",
        "r = jnp.where(jnp.abs(v_rel) <= self.elastic_velocity, 1.0, r)",
        ("tests/test_restitution.py", "tests/test_granular.py"), "jax: a collision at |v_rel| = v_e is elastic"),
    Bug("review-jax-tc-equal", "granjax/granular/_jax.py", "recent = (when - a[:, 4] < law.tc_time)",
        "recent = (when - a[:, 4] <= law.tc_time)", ("tests/test_granular.py", "tests/test_properties.py"),
        "jax TC model: a left particle that collided exactly t_c ago still collides elastically"),
    Bug("review-jax-window", "granjax/granular/_jax.py", "full = window_collisions >= window",
        "full = window_collisions > window", ("tests/test_granular.py",),
        "jax guard: a window closes only after more than `window` collisions"),
    Bug("review-native-tolerance-equal", CORE, "return 1.0 - r < law->elastic_tolerance ? 1.0 : r;",
        "return 1.0 - r <= law->elastic_tolerance ? 1.0 : r;", GRANULAR_TESTS,
        "native: a collision with 1 - r = elastic_tolerance is made elastic"),
    Bug("review-native-stall-patience", CORE, "if (w->stalls > 0 && w->stalls >= guard->stall_patience)",
        "if (w->stalls > 0 && w->stalls > guard->stall_patience)", GRANULAR_TESTS,
        "native guard: the stall rule stops one window late"),
    Bug("review-reference-step-equal", "granjax/reference/granular.py", "return 1.0 if u < delta else r0",
        "return 1.0 if u <= delta else r0", ("tests/test_granular.py", "tests/test_engines.py"),
        "reference sigma = inf step: v_rel = delta counted as elastic"),
    Bug("review-reference-elastic-velocity-equal", "granjax/reference/granular.py",
        "if 1.0 - value < tolerance or abs(float(v_rel)) < floor:",
        "if 1.0 - value < tolerance or abs(float(v_rel)) <= floor:",
        ("tests/test_granular.py", "tests/test_engines.py"), "reference: a collision at |v_rel| = v_e is elastic"),
    Bug("review-output-times-repeat", "granjax/validate.py", "    if np.any(np.diff(array) <= 0):\n",
        "    if np.any(np.diff(array) < 0):\n", ("tests/test_simulate.py", "tests/test_cli.py"),
        "output times that repeat a value are accepted (strictly increasing no longer enforced)"),
    Bug("review-end-time-equal", "granjax/validate.py", "if not math.isfinite(t) or np.any(t < start):",
        "if not math.isfinite(t) or np.any(t <= start):", ("tests/test_granular.py", "tests/test_simulate.py"),
        "advancing a state to its own time (t = state.time) is refused"),
    Bug("native-tc-equal", CORE, "if (last && (when - last[k] < law->tc_time || when - last[j] < law->tc_time))",
        "if (last && (when - last[k] <= law->tc_time || when - last[j] <= law->tc_time))",
        ("tests/test_properties.py", "tests/test_granular.py"),
        "native TC model: a particle that collided exactly t_c ago still collides elastically"),
    Bug("switch-interval", ISLANDS, "done += interval, step *= 2;", "done += interval, step *= 4;", GHOST_TESTS,
        "switch: the ordered loop's intervals grow by 4, so islands take over later than the documented checks"),
    Bug("tc-memory-row-time", "granjax/granular/_shared.py",
        "return jnp.asarray(state.last_collision, jnp.float64) - state.time[:, None]",
        "return jnp.asarray(state.last_collision, jnp.float64) - state.time[0]", ("tests/test_granular.py",),
        "TC memory relative to the first realization's time: rows at other times remember wrongly"),
    Bug("resume-from-chunk-start", "granjax/simulate.py", "done = resumed.done if resumed is not None else 0",
        "done = resumed.done - resumed.done % len(times) if resumed is not None else 0",
        ("tests/test_resume.py",),
        "resume recomputes the interrupted chunk from its start (the same bits, the work again)"),

    Bug("review2-islands-from-relative", "granjax/granular/native/granular_ffi.cc",
        "islands_from->typed_data()[r] = start + switched;", "islands_from->typed_data()[r] = switched;",
        ("tests/test_ghost.py", "tests/test_native.py"),
        "islands_from relative to the call's start, not absolute (wrong for states not at t = 0)"),
    Bug("review2-switch-from-ordered-throughout", "granjax/granular/native/island_core.h",
        "    if (done < stop) {\n        *islands_from = done;",
        "    *islands_from = done;\n    if (done < stop) {",
        ("tests/test_ghost.py", "tests/test_native.py"),
        "switch: where the ordered loop ran throughout, islands_from is the end time instead of inf"),
    Bug("review2-switch-guard-reached", "granjax/granular/native/island_core.h",
        "total.status = part.status, total.reached = done + part.reached;",
        "total.status = part.status, total.reached = part.reached;",
        ("tests/test_ghost.py", "tests/test_granular.py"),
        "switch: a guard stop in a later ordered interval reports the time reached from that interval's start"),
    Bug("review2-merge-wrap-shift", "granjax/granular/native/island_core.h",
        "shift = a == w->wrap ? (keep == a ? w->length : -w->length) : 0.0;",
        "shift = a == w->wrap ? (keep == a ? -w->length : w->length) : 0.0;",
        ("tests/test_ghost.py",),
        "island merge across the wrap shifts the moved ghosts by L the wrong way (2L off)"),
    Bug("review2-arrive-rank-reuse", "granjax/granular/native/island_core.h",
        ("ig_push(w, I, x0, v, side > 0 ? ++I->maxrank : --I->minrank, s);",
         "const int64_t rank = side > 0 ? ++I->maxrank : --I->minrank;"),
        ("ig_push(w, I, x0, v, side > 0 ? I->maxrank++ : --I->minrank, s);",
         "const int64_t rank = side > 0 ? I->maxrank++ : --I->minrank;"),
        ("tests/test_ghost.py",),
        "a ghost joining at the right end takes the top rank already held: two share it, a crossing is lost"),
    Bug("review2-trail-handover-meet", "granjax/granular/native/island_core.h",
        "                ig_meet(&w, I->prev, s);\n                ig_key(&w, I->prev);",
        "                ig_meet(&w, a, s);\n                ig_key(&w, a);",
        ("tests/test_ghost.py",),
        "trailing hand-over recomputes the island's own boundary time, not the previous island's"),
    Bug("review2-check-both-inf", "granjax/granular/native/island_core.h",
        "    return a == b || fabs(a - b) <= fmax(rounding, 1e-9 * fmax(1.0, fmax(fabs(a), fabs(b))));",
        "    return fabs(a - b) <= fmax(rounding, 1e-9 * fmax(1.0, fmax(fabs(a), fabs(b))));",
        ("tests/test_ghost.py",),
        "ig_check: two infinite event times (inf - inf = NaN) are not taken as equal, so the checker aborts on correct worlds"),
    Bug("review2-pythonfloats-round-trunc", "granjax/restitution.py",
        "round = staticmethod(lambda value: float(round(value)) if math.isfinite(value) else value)",
        "round = staticmethod(lambda value: float(int(value)) if math.isfinite(value) else value)",
        ("tests/test_restitution.py", "tests/test_engines.py", "tests/test_granular.py"),
        "PythonFloats.round truncates toward zero: the reference's exp reduces to |r| < ln 2 and differs from the kernel in the last bits"),
    Bug("review2-reference-pow", "granjax/reference/granular.py",
        "power = elementary_exp(sigma * elementary_log(s, PythonFloats), PythonFloats) if s > 0 else 0.0",
        "power = s**sigma if s > 0 else 0.0",
        ("tests/test_restitution.py", "tests/test_engines.py", "tests/test_granular.py"),
        "reference coefficient takes s^sigma from libm pow instead of the engines' e^(sigma ln s): not bit for bit with the kernel"),
    Bug("review2-jackknife-factor", "granjax/ensemble.py",
        "return np.sqrt((count - 1) / count * np.sum(",
        "return np.sqrt(1 / (count - 1) * np.sum(",
        ("tests/test_ensemble.py", "tests/test_analysis.py", "tests/test_theory.py"),
        "jackknife_stderr uses the sample variance 1/(n-1) instead of the jackknife factor (n-1)/n"),
    Bug("review2-pmass-jackknife-axis", "experiments/pmass.py",
        "error = jackknife_stderr(slopes)", "error = jackknife_stderr(slopes, axis=1)",
        ("tests/test_experiments.py",),
        "pmass flat_tolerance: jackknife over the density bins instead of the realizations"),
    Bug("bench-baseline-elastic-velocity", "benchmarks/c/granular_heap.c", "        if (u < law->elastic_velocity)",
        "        if (u < 0.0 * law->elastic_velocity)", ("tests/test_native.py",),
        "C baseline: --elastic-velocity is read but its r = 1 rule never applies"),
    Bug("review2-cluster-unit-counts", "granjax/distributed.py",
        "state, counts, measured = work.unit(state, rows, t, chunk.collisions)",
        "state, counts, measured = work.unit(state, rows, t, np.zeros_like(chunk.collisions))",
        ("tests/test_distributed.py",),
        "cluster units restart the cumulative collision counts at zero at every output time"),
]
"""The bugs of the issue (native-step ... native-patience) first, then others near each engine and feature."""


def copy_tree(destination: Path) -> None:
    """The working tree's files that git tracks or does not ignore."""
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                            capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, listed):
        source = ROOT / name
        if source.is_file():
            target = destination / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)


def plant(bug: Bug, tree: Path) -> bool:
    """Apply ``bug`` to the copy at ``tree``; False when a text is not there exactly once."""
    path = tree / bug.file
    text = path.read_text()
    for old, new in bug.replacements():
        if text.count(old) != 1:
            return False
        text = text.replace(old, new)
    path.write_text(text)
    return True


def environment(tree: Path, cache: Path) -> dict:
    """The tests' environment: the copy's package and a kernel cache beside the copies."""
    return dict(os.environ, PYTHONPATH=str(tree), GRANJAX_CACHE_DIR=str(cache), MPLBACKEND="Agg")


def kernel_build_failure(bug: Bug, tree: Path, cache: Path) -> str | None:
    """Why the copy's native kernel does not build (a bug in its sources that no
    longer compiles would otherwise only skip the native tests), or None."""
    if not bug.file.startswith("granjax/granular/native/"):
        return None
    check = ("from granjax.granular import native; reason = native.unavailable_reason(); "
             "print(reason or '', end='')")
    done = subprocess.run([sys.executable, "-c", check], cwd=tree, env=environment(tree, cache),
                          capture_output=True, text=True)
    if done.returncode == 0 and not done.stdout:
        return None
    lines = (done.stdout or done.stderr).strip().splitlines()
    return lines[0][:160] if lines else f"status {done.returncode}"


def run_tests(bug: Bug, tree: Path, cache: Path, workers: int, timeout: int) -> tuple[str, str]:
    """('caught' | 'NOT caught' | 'error', the first failing test or the reason)."""
    env = environment(tree, cache)
    command = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
               *(["-n", str(workers)] if workers > 1 else []), *bug.tests]
    try:
        done = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "error", f"no verdict in {timeout} s"
    failed = [found.group(2) for found in re.finditer(r"^(FAILED|ERROR) +(\S+)", done.stdout, re.MULTILINE)]
    if done.returncode == 0:
        return "NOT caught", ""
    if done.returncode == 1 or done.returncode < 0 or failed:
        return "caught", failed[0] if failed else f"the test process died (status {done.returncode})"
    return "error", (done.stdout + done.stderr).strip().splitlines()[-1][:200]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--list", action="store_true", help="list the bugs and exit")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="plant only these bugs")
    parser.add_argument("--workers", type=int, default=2, help="pytest-xdist workers per bug (default 2)")
    parser.add_argument("--timeout", type=int, default=1800, help="seconds per bug (default 1800)")
    args = parser.parse_args(argv)
    bugs = [bug for bug in BUGS if not args.only or bug.name in args.only]
    unknown = set(args.only or ()) - {bug.name for bug in BUGS}
    if unknown:
        parser.error(f"unknown bug(s): {', '.join(sorted(unknown))}")
    if args.list:
        for bug in bugs:
            print(f"{bug.name:24} {bug.file}: {bug.what} [{' '.join(bug.tests)}]")
        return 0
    caught = planted = 0
    with tempfile.TemporaryDirectory(prefix="granjax-bugs-") as scratch:
        cache = Path(scratch) / "cache"
        for bug in bugs:
            tree = Path(scratch) / bug.name
            copy_tree(tree)
            if not plant(bug, tree):
                print(f"{bug.name:24} stale: its text is not in {bug.file} exactly once", flush=True)
                continue
            failure = kernel_build_failure(bug, tree, cache)
            if failure is not None:
                print(f"{bug.name:24} stale: the planted kernel does not build ({failure})", flush=True)
                continue
            started = time.perf_counter()
            verdict, detail = run_tests(bug, tree, cache, args.workers, args.timeout)
            planted += 1
            caught += verdict == "caught"
            print(f"{bug.name:24} {verdict:10} {time.perf_counter() - started:6.0f} s  {detail}", flush=True)
            shutil.rmtree(tree)
    print(f"mutation score: {caught} / {planted} planted bugs caught")
    return 0 if caught == planted else 1


if __name__ == "__main__":
    sys.exit(main())
