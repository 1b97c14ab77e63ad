/* Exact island engine for every gas whose restitution is exactly 1 below a
 * relative speed T (one realization): the step restitution (sigma = inf, T = delta),
 * an elastic velocity v_e (T = v_e), an elastic tolerance (T where 1 - r reaches
 * it), or several (T the largest; ig_elastic_below).
 *
 * A contiguous run of particles whose velocities span less than T (an island)
 * collides only elastically inside, for ever: an elastic collision of equal masses
 * swaps the velocities, which is the same as two free "ghosts" passing through each
 * other. So an island is a set of free lines x0 + v s (s: time since the start of
 * the call); its particle at the right end is its leading ghost (largest position),
 * at the left end its trailing ghost. Events, in time order:
 * - boundary: the leading ghost of an island meets the trailing ghost of the
 *   next one (a collision of the ordered picture, with r(v_rel) of the ordered
 *   loop, gj_coefficient);
 * - tournament: a certificate of the island's tournament falls due (two of its
 *   ghosts cross; where one was an end ghost, another becomes the leading or
 *   trailing one: an elastic collision at the island's end).
 * After a boundary collision the ghost now at each end joins that island if
 * the span stays below T, else it becomes an island of its own; then
 * neighbouring islands whose union spans less than T merge.
 *
 * Collisions are counted exactly: a boundary collision is one; a collision
 * inside an island is a crossing of two of its ghosts. Each ghost carries a
 * rank, ordered as the positions of each pair of members at the start of their
 * co-membership (members join only at the ends, beyond every other member), so
 * a ghost leaving from the right end crossed exactly the members ranked above
 * it (the island's rank counter counts them), and at the end of the call the
 * remaining crossings are the inversions between rank order and position order.
 *
 * Positions are unwrapped in one frame from the first island to the last; the
 * ring's wrap lies at the right boundary of island `wrap`, across which the
 * next island's positions are compared with + L. Each island holds its ghosts
 * as arrays (x0, v, rank) of slots, a kinetic tournament over the slots for its
 * end ghosts and velocity span, and a rank counter (island_tree.h): every event
 * costs O(log m) in the island size m. A ghost that leaves leaves its slot empty
 * (one tournament walk) for the next one that joins.
 */
#ifndef GRANJAX_ISLAND_CORE_H
#define GRANJAX_ISLAND_CORE_H

#include <math.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "granular_core.h"
#include "island_tree.h"

typedef struct {
    double *x0, *v;
    int64_t *rank, count, slots, hole, cap; /* count ghosts in slots 0 .. slots - 1; an empty slot has v NaN
                                               and the next empty slot as rank, from `hole` (-1: none) */
    it_tree ends;   /* the leading and trailing ghosts, their certificates and the velocity span */
    it_ranks ranks; /* the members by rank, for crossing counts */
    double meet;    /* boundary event with the next island */
    int64_t prev, next, minrank, maxrank;
    int alive;
} ig_island;

typedef struct {
    double length, threshold; /* islands span less than threshold (T) */
    const gj_law *law;
    double saturation;
    int steps;
    ig_island *is;
    int64_t wrap, *free_ids, free_count;
    gj_heap heap; /* islands by their next event time */
    int64_t collisions;
    jmp_buf out_of_memory; /* an island that cannot grow ends the call */
} ig_world;

static inline it_lines ig_lines(const ig_island *I) {
    const it_lines g = {I->x0, I->v, I->rank};
    return g;
}

static inline double ig_at(const ig_island *I, int64_t c, double s) { return I->x0[c] + I->v[c] * s; }
static inline int ig_holds(const ig_island *I, int64_t c) { return !isnan(I->v[c]); }
static inline int64_t ig_lead(const ig_island *I) { return it_end(&I->ends, +1); }
static inline int64_t ig_trail(const ig_island *I) { return it_end(&I->ends, -1); }
static inline double ig_vmin(const ig_island *I) { return I->ends.node[1].vmin; }
static inline double ig_vmax(const ig_island *I) { return I->ends.node[1].vmax; }

/* The gap at time s from island id's leading ghost to the next island's trailing one. */
static double ig_gap_after(const ig_world *w, int64_t id, double s) {
    const ig_island *I = &w->is[id], *J = &w->is[I->next];
    return ig_at(J, ig_trail(J), s) + (id == w->wrap ? w->length : 0.0) - ig_at(I, ig_lead(I), s);
}

/* When island id's leading ghost meets the next island's trailing ghost, seen at time s. */
static double ig_meet_time(const ig_world *w, int64_t id, double s) {
    const ig_island *I = &w->is[id], *J = &w->is[I->next];
    const double closing = I->v[ig_lead(I)] - J->v[ig_trail(J)];
    if (I->next == id && I->count == 1) return INFINITY; /* one ghost on the ring */
    return closing > 0 ? s + fmax(ig_gap_after(w, id, s), 0.0) / closing : INFINITY;
}

static void ig_meet(ig_world *w, int64_t id, double s) { w->is[id].meet = ig_meet_time(w, id, s); }

static void ig_key(ig_world *w, int64_t id) {
    const ig_island *I = &w->is[id];
    gj_update(&w->heap, id, fmin(I->meet, it_due(&I->ends)));
}

/* Ghost (x0, v) of rank `rank` joins island I at time s, in the slot that the last
 * ghost to leave left empty, else in a new one. */
static int64_t ig_push(ig_world *w, ig_island *I, double x0, double v, int64_t rank, double s) {
    int64_t slot;
    if (I->count == 0) { /* a fresh island: its slots and rank counter start over */
        I->slots = 0, I->hole = -1;
        it_ranks_restart(&I->ranks, rank);
    }
    if (I->hole < 0 && I->slots == I->cap) {
        const int64_t cap = I->cap ? 2 * I->cap : 4;
        double *x0s = (double *)realloc(I->x0, (size_t)cap * sizeof(double));
        double *vs = x0s ? (double *)realloc(I->v, (size_t)cap * sizeof(double)) : NULL;
        int64_t *ranks = vs ? (int64_t *)realloc(I->rank, (size_t)cap * sizeof(int64_t)) : NULL;
        if (x0s) I->x0 = x0s;
        if (vs) I->v = vs;
        if (!ranks) longjmp(w->out_of_memory, 1);
        I->rank = ranks, I->cap = cap;
    }
    if (it_ranks_cover(&I->ranks, I->count ? (rank < I->minrank ? rank : I->minrank) : rank,
                       I->count ? (rank > I->maxrank ? rank : I->maxrank) : rank) < 0)
        longjmp(w->out_of_memory, 1);
    if (I->hole >= 0) slot = I->hole, I->hole = I->rank[slot];
    else slot = I->slots++;
    I->x0[slot] = x0, I->v[slot] = v, I->rank[slot] = rank, ++I->count;
    it_ranks_add(&I->ranks, rank, 1);
    if ((I->count == 1 ? it_start(&I->ends, ig_lines(I), s) : it_push(&I->ends, ig_lines(I), slot, s)) < 0)
        longjmp(w->out_of_memory, 1);
    return slot;
}

/* The ghost in slot c leaves at time s; the slot is empty. */
static void ig_remove(ig_island *I, int64_t c, double s) {
    it_ranks_add(&I->ranks, I->rank[c], -1);
    I->v[c] = NAN, I->rank[c] = I->hole, I->hole = c, --I->count;
    it_set(&I->ends, ig_lines(I), c, 0, s);
}

/* Ranks that leaving members left sparse (a range over 4 count + 64) become
 * 0 .. count - 1 in the same order (each member's new rank: the members ranked
 * below it), so the rank counter stays O(count). */
static void ig_compact_ranks(ig_world *w, ig_island *I) {
    int64_t c;
    if (I->maxrank - I->minrank + 1 <= 4 * I->count + 64) return;
    for (c = 0; c < I->slots; ++c)
        if (ig_holds(I, c)) I->rank[c] = it_ranks_below(&I->ranks, I->rank[c]);
    I->minrank = 0, I->maxrank = I->count - 1;
    it_ranks_restart(&I->ranks, 0);
    if (it_ranks_cover(&I->ranks, 0, I->count - 1) < 0) longjmp(w->out_of_memory, 1);
    for (c = 0; c < I->slots; ++c)
        if (ig_holds(I, c)) it_ranks_add(&I->ranks, I->rank[c], 1);
}

/* Members of I a ghost of rank r leaving from the right end (side > 0) or the
 * left end crossed: those ranked above (below) it. */
static int64_t ig_crossed(const ig_island *I, int64_t r, int side) {
    return side > 0 ? it_ranks_above(&I->ranks, r) : it_ranks_below(&I->ranks, r);
}

static void ig_free_island(ig_island *I) {
    free(I->x0), free(I->v), free(I->rank), free(I->ends.node), free(I->ranks.sum);
}

static int64_t ig_new_island(ig_world *w) {
    const int64_t id = w->free_ids[--w->free_count];
    ig_island *I = &w->is[id];
    I->count = 0, I->alive = 1, I->meet = INFINITY;
    it_clear(&I->ends);
    return id;
}

static void ig_drop_island(ig_world *w, int64_t id) {
    w->is[id].count = 0, w->is[id].alive = 0;
    gj_update(&w->heap, id, INFINITY);
    w->free_ids[w->free_count++] = id;
}

/* A new island right of `left`; in_left_frame: its ghosts are in left's frame
 * (so a wrap at left's right boundary is now at the new island's). */
static int64_t ig_insert_after(ig_world *w, int64_t left, int in_left_frame) {
    const int64_t id = ig_new_island(w), right = w->is[left].next;
    w->is[id].prev = left, w->is[id].next = right;
    w->is[left].next = id, w->is[right].prev = id;
    if (w->wrap == left && in_left_frame) w->wrap = id;
    return id;
}

/* Merge the adjacent islands a (left) and b at time s if their union spans
 * less than T; the smaller moves into the larger, its ranks beyond the
 * larger's on its side. Returns the union, or -1. */
static int64_t ig_merge(ig_world *w, int64_t a, int64_t b, double s) {
    ig_island *A = &w->is[a], *B = &w->is[b];
    int64_t keep, move, c, offset;
    double shift;
    ig_island *K, *M;
    if (a == b || !(fmax(ig_vmax(A), ig_vmax(B)) - fmin(ig_vmin(A), ig_vmin(B)) < w->threshold)) return -1;
    keep = A->count >= B->count ? a : b;
    move = keep == a ? b : a;
    shift = a == w->wrap ? (keep == a ? w->length : -w->length) : 0.0; /* across the wrap */
    K = &w->is[keep], M = &w->is[move];
    ig_compact_ranks(w, K), ig_compact_ranks(w, M);
    offset = keep == a ? K->maxrank + 1 - M->minrank : K->minrank - 1 - M->maxrank;
    for (c = 0; c < M->slots; ++c)
        if (ig_holds(M, c)) ig_push(w, K, M->x0[c] + shift, M->v[c], M->rank[c] + offset, s);
    if (keep == a) K->maxrank = M->maxrank + offset, K->next = M->next, w->is[M->next].prev = keep;
    else K->minrank = M->minrank + offset, K->prev = M->prev, w->is[M->prev].next = keep;
    if (w->wrap == a) w->wrap = keep == a ? a : K->prev; /* merged across the wrap */
    else if (w->wrap == b) w->wrap = keep;                /* the wrap is at the union's right */
    ig_drop_island(w, move);
    return keep;
}

/* Greedy merges of island id with its neighbours; returns the island holding it. */
static int64_t ig_merge_around(ig_world *w, int64_t id, double s) {
    for (;;) {
        int64_t m = ig_merge(w, id, w->is[id].next, s);
        if (m < 0) m = ig_merge(w, w->is[id].prev, id, s);
        if (m < 0) return id;
        id = m;
    }
}

/* Island I's velocities and v span less than T. */
static int ig_fits(const ig_world *w, const ig_island *I, double v) {
    return it_max(ig_vmax(I), v) - it_min(ig_vmin(I), v) < w->threshold;
}

/* Ghost (x0, v) arrives at the right end (side > 0) or the left end of island
 * id at time s, beyond all its members. Returns the island that holds it: id,
 * or a new one next to id where it would make id span T. */
static int64_t ig_arrive(ig_world *w, int64_t id, double x0, double v, int side, double s) {
    ig_island *I = &w->is[id];
    if (I->count == 0) {
        I->minrank = I->maxrank = 0;
        ig_push(w, I, x0, v, 0, s);
        return id;
    }
    if (!ig_fits(w, I, v))
        return ig_arrive(w, ig_insert_after(w, side > 0 ? id : I->prev, side > 0), x0, v, side, s);
    ig_compact_ranks(w, I);
    ig_push(w, I, x0, v, side > 0 ? ++I->maxrank : --I->minrank, s);
    return id;
}

/* The end ghost in slot c of island id leaves at time s, and ghost (x0, v)
 * arrives at that end (side > 0: the right end): into c when the island's span
 * with both stays below T (so it does without c), else by ig_arrive. Returns
 * the island that holds the arrival. */
static int64_t ig_take_over(ig_world *w, int64_t id, int64_t c, double x0, double v, int side, double s) {
    ig_island *I = &w->is[id];
    if (!ig_fits(w, I, v)) {
        ig_remove(I, c, s);
        return ig_arrive(w, id, x0, v, side, s);
    }
    ig_compact_ranks(w, I);
    {
        const int64_t rank = side > 0 ? ++I->maxrank : --I->minrank;
        if (it_ranks_cover(&I->ranks, I->minrank, I->maxrank) < 0) longjmp(w->out_of_memory, 1);
        it_ranks_add(&I->ranks, I->rank[c], -1);
        I->x0[c] = x0, I->v[c] = v, I->rank[c] = rank;
        it_ranks_add(&I->ranks, rank, 1);
    }
    it_set(&I->ends, ig_lines(I), c, 1, s);
    return id;
}

static void ig_boundary(ig_world *w, int64_t a, double s) {
    const int64_t b = w->is[a].next;
    ig_island *A = &w->is[a], *B = &w->is[b];
    const int64_t ga = ig_lead(A), hb = ig_trail(B);
    const double offset = a == w->wrap ? w->length : 0.0;
    const double xa = ig_at(A, ga, s), xb = ig_at(B, hb, s) + offset;
    const double va = A->v[ga], vb = B->v[hb];
    const double r = gj_coefficient(w->law, w->saturation, w->steps, va - vb);
    double in_a_x0, in_a_v, in_b_x0, in_b_v;
    int64_t ia, ib;
    ++w->collisions;
    if (r == 1.0) { /* the ghosts pass: hb now ends a, ga starts b */
        in_a_x0 = B->x0[hb] + offset, in_a_v = vb;
        in_b_x0 = A->x0[ga] - offset, in_b_v = va;
    } else {
        const double mid = xa + (xb - xa) / 2, keep = (1.0 - r) / 2, give = (1.0 + r) / 2;
        in_a_v = va * keep + vb * give, in_b_v = vb * keep + va * give;
        in_a_x0 = mid - in_a_v * s, in_b_x0 = mid - offset - in_b_v * s;
    }
    if (a == b) { /* a ring of one island */
        const int64_t ra = A->rank[ga], rb = A->rank[hb];
        w->collisions += ig_crossed(A, ra, +1) + ig_crossed(A, rb, -1) - (ra < rb); /* their own pair once */
        ig_remove(A, ga, s);
        ig_remove(A, hb, s);
        ia = ig_arrive(w, a, in_a_x0, in_a_v, +1, s);
        ib = ig_arrive(w, b, in_b_x0, in_b_v, -1, s);
    } else {
        w->collisions += ig_crossed(A, A->rank[ga], +1) + ig_crossed(B, B->rank[hb], -1);
        ia = ig_take_over(w, a, ga, in_a_x0, in_a_v, +1, s);
        ib = ig_take_over(w, b, hb, in_b_x0, in_b_v, -1, s);
    }
    ia = ig_merge_around(w, ia, s);
    ib = w->is[ib].alive ? ig_merge_around(w, ib, s) : ia;
    /* new boundary times and keys from the island left of in_a's to the one right of in_b's */
    {
        const int64_t B2 = ib, A2 = w->is[B2].prev;
        const int64_t touched[4] = {w->is[A2].prev, A2, B2, w->is[B2].next};
        int t;
        for (t = 0; t < 4; ++t) {
            ig_meet(w, touched[t], s);
            ig_key(w, touched[t]);
        }
    }
}

/* Bottom-up merge sort of the slots idx[0, m) of I into ring order
 * (it_ahead, trailing first), at[slot]: the slot's position; tmp: m slots. */
static void ig_sort(const ig_island *I, int64_t *idx, int64_t *tmp, int64_t m, const double *at) {
    const it_lines g = ig_lines(I);
    int64_t width, i;
    for (width = 1; width < m; width *= 2) {
        for (i = 0; i < m; i += 2 * width) {
            const int64_t mid = i + width < m ? i + width : m, hi = i + 2 * width < m ? i + 2 * width : m;
            int64_t a = i, b = mid, k = i;
            while (a < mid && b < hi) {
                tmp[k++] = it_ahead(g, idx[a], at[idx[a]], idx[b], at[idx[b]]) ? idx[b++] : idx[a++];
            }
            while (a < mid) tmp[k++] = idx[a++];
            while (b < hi) tmp[k++] = idx[b++];
        }
        memcpy(idx, tmp, (size_t)m * sizeof *idx);
    }
}

/* The pairs i < j with r[i] > r[j], counted by merge sort (r ends sorted); tmp: m slots. */
static int64_t ig_inversions(int64_t *r, int64_t *tmp, int64_t m) {
    int64_t width, i, count = 0;
    for (width = 1; width < m; width *= 2) {
        for (i = 0; i < m; i += 2 * width) {
            const int64_t mid = i + width < m ? i + width : m, hi = i + 2 * width < m ? i + 2 * width : m;
            int64_t a = i, b = mid, k = i;
            while (a < mid && b < hi) {
                if (r[b] < r[a]) count += mid - a, tmp[k++] = r[b++];
                else tmp[k++] = r[a++];
            }
            while (a < mid) tmp[k++] = r[a++];
            while (b < hi) tmp[k++] = r[b++];
        }
        memcpy(r, tmp, (size_t)m * sizeof *r);
    }
    return count;
}

/* The relative speed T below which the law's r is exactly 1 (0: none): the
 * largest of the elastic velocity, delta for the step restitution and, with an
 * elastic tolerance, the speed where 1 - r reaches it, taken from the formula a
 * factor 1 - 1e-9 low and lowered until gj_coefficient gives 1 there (r falls
 * monotonically with |v_rel| in every step of its evaluation). inf when every
 * collision is elastic. */
static double ig_elastic_below(const gj_law *law) {
    double below = fmax(law->elastic_velocity, 0.0);
    if (law->step) below = fmax(below, law->delta);
    if (law->elastic_tolerance > 0) {
        const double saturation = gj_saturation(law);
        const int steps = gj_power_steps(law->sigma);
        double u;
        int tries;
        if (1.0 - law->r0 < law->elastic_tolerance) return INFINITY;
        if (law->step || !(law->delta > 0)) return below;
        u = law->delta * pow(-log1p(-law->elastic_tolerance / (1.0 - law->r0)), 1.0 / law->sigma) * (1.0 - 1e-9);
        for (tries = 0; tries < 64 && gj_coefficient(law, saturation, steps, u) != 1.0; ++tries) u *= 1.0 - 1e-9;
        if (tries < 64) below = fmax(below, u);
    }
    return below;
}

/* End of the greedy island from particle i (ring order): the first j > i such
 * that v[i..j] spans T or more, or n. */
static int64_t ig_run_end(int64_t n, const double *v, int64_t i, double threshold) {
    double lo = v[i], hi = v[i];
    int64_t end = i + 1;
    for (; end < n && fmax(hi, v[end]) - fmin(lo, v[end]) < threshold; ++end)
        lo = fmin(lo, v[end]), hi = fmax(hi, v[end]);
    return end;
}

/* Particle-weighted mean size of the greedy islands of velocities v (ring
 * order) below the span T: the measure the engine's switch reads. */
static double ig_mean_island_size(int64_t n, const double *v, double threshold) {
    double weighted = 0.0;
    int64_t i, end;
    for (i = 0; i < n; i = end) {
        end = ig_run_end(n, v, i, threshold);
        weighted += (double)(end - i) * (double)(end - i);
    }
    return weighted / (double)n;
}

#ifdef IG_CHECK
#include <stdio.h>

static void ig_fail(const char *what, int64_t id, double s) {
    fprintf(stderr, "island check failed at s = %.17g, island %lld: %s\n", s, (long long)id, what);
    abort();
}

/* Two event times that agree to rounding: both inf, or within 1e-9 of their size or
 * within `rounding` (ig_time_rounding). */
static int ig_close_times(double a, double b, double rounding) {
    return a == b || fabs(a - b) <= fmax(rounding, 1e-9 * fmax(1.0, fmax(fabs(a), fabs(b))));
}


/* How far rounding can move the gap between ghost a of I and ghost b of J at time s:
 * 64 ulp of their starting points and of the distances travelled. */
static double ig_gap_rounding(const ig_island *I, int64_t a, const ig_island *J, int64_t b, double s) {
    return 64 * 0x1.0p-52 * (fabs(I->x0[a]) + fabs(J->x0[b]) + fabs(s) * (fabs(I->v[a]) + fabs(J->v[b])));
}

/* How far rounding can move the time the two meet, seen at s or earlier: the gap's
 * rounding over their closing speed (a nearly comoving pair meets at a time that
 * rounding moves by far more than the time's own ulp). */
static double ig_time_rounding(const ig_island *I, int64_t a, const ig_island *J, int64_t b, double s) {
    const double closing = fabs(I->v[a] - J->v[b]);
    return closing > 0 ? ig_gap_rounding(I, a, J, b, s) / closing : INFINITY;
}

/* Ghost a is beyond ghost b at the side's end of island I just after time s, with
 * positions that agree to rounding (ig_gap_rounding) taken as one point: ghosts that
 * meet at s in exact arithmetic differ by rounding there. */
static int ig_beyond_after(const ig_island *I, int side, int64_t a, int64_t b, double s) {
    const double xa = ig_at(I, a, s), xb = ig_at(I, b, s);
    const double at_a = fabs(xa - xb) <= ig_gap_rounding(I, a, I, b, s) ? xb : xa;
    return side > 0 ? it_ahead(ig_lines(I), a, at_a, b, xb) : it_ahead(ig_lines(I), b, xb, a, at_a);
}

/* The island's tournament and rank counter at time s, against scans: every leaf is
 * its slot; every node's end ghosts are its children's, the one beyond the other unless
 * their certificate is due at s to rounding, with the certificate a fresh computation
 * gives, the exact velocity span and the earliest certificate below; the root's ends
 * are beyond every member; the rank counter covers the ranks and counts the members
 * ranked above and below each one. */
static void ig_check_structures(const ig_island *I, int64_t id, double s) {
    const it_tree *t = &I->ends;
    const it_lines g = ig_lines(I);
    int64_t c, d, u;
    int side;
    if (t->cap < 2 || t->cap < I->slots || (t->cap & (t->cap - 1))) ig_fail("the tournament has no room", id, s);
    for (c = 0; c < t->cap; ++c) {
        const it_node *leaf = &t->node[t->cap + c];
        const int present = c < I->slots && ig_holds(I, c);
        if (leaf->end[0] != (present ? c : -1) || leaf->end[1] != leaf->end[0] || leaf->due != INFINITY ||
            leaf->vmin != (present ? I->v[c] : INFINITY) || leaf->vmax != (present ? I->v[c] : -INFINITY))
            ig_fail("a leaf is not its slot", id, s);
    }
    for (u = t->cap - 1; u >= 1; --u) {
        const it_node *node = &t->node[u], *l = &t->node[2 * u], *r = &t->node[2 * u + 1];
        for (side = -1; side <= 1; side += 2) {
            const int k = side > 0;
            const int64_t a = l->end[k], b = r->end[k], end = node->end[k], other = end == a ? b : a;
            if (a < 0 || b < 0) {
                if (end != (a < 0 ? b : a) || node->pass[k] != INFINITY) ig_fail("a node without a pair", id, s);
                continue;
            }
            if (end != a && end != b) ig_fail("a node's end is neither child's", id, s);
            if (!ig_close_times(it_passing_time(g, side, end, other, s), node->pass[k],
                                ig_time_rounding(I, end, I, other, s)))
                ig_fail("a certificate is not the passing of its pair", id, s);
            if (ig_beyond_after(I, side, other, end, s) && !ig_close_times(node->pass[k], s, ig_time_rounding(I, end, I, other, s)))
                ig_fail("a node's end is passed and no certificate is due", id, s);
        }
        if (node->vmin != fmin(l->vmin, r->vmin) || node->vmax != fmax(l->vmax, r->vmax))
            ig_fail("a node's velocity span is not its children's", id, s);
        if (node->due != fmin(fmin(node->pass[0], node->pass[1]), fmin(l->due, r->due)))
            ig_fail("a node's due time is not its earliest certificate", id, s);
    }
    for (side = -1; side <= 1; side += 2)
        for (c = 0; c < I->slots; ++c)
            if (ig_holds(I, c) && c != it_end(t, side) && ig_beyond_after(I, side, c, it_end(t, side), s) &&
                !ig_close_times(it_due(t), s, ig_time_rounding(I, it_end(t, side), I, c, s)))
                ig_fail(side > 0 ? "a ghost is ahead of the leading one" : "a ghost is behind the trailing one", id, s);
    if (I->ranks.total != I->count) ig_fail("the rank counter does not hold the members", id, s);
    for (c = 0; c < I->slots; ++c) {
        int64_t above = 0, below = 0;
        if (!ig_holds(I, c)) continue;
        if (I->rank[c] < I->ranks.origin || I->rank[c] >= I->ranks.origin + I->ranks.size)
            ig_fail("a rank outside the rank counter", id, s);
        for (d = 0; d < I->slots; ++d)
            if (ig_holds(I, d)) above += I->rank[d] > I->rank[c], below += I->rank[d] < I->rank[c];
        if (it_ranks_above(&I->ranks, I->rank[c]) != above || it_ranks_below(&I->ranks, I->rank[c]) != below)
            ig_fail("the rank counter miscounts", id, s);
    }
}

/* Every invariant of the world at time s, by scans (the debug build, -DIG_CHECK): the
 * islands form one ring holding the n ghosts once each; an island's velocities span less
 * than T; ranks are distinct within [minrank, maxrank]; the tournament and the rank
 * counter (ig_check_structures); boundary times are the meetings a fresh computation
 * gives; islands keep their ring order; each live island's heap key is its next event,
 * and no other island is live. */
static void ig_check(const ig_world *w, int64_t n, double s) {
    int64_t id = w->wrap, islands = 0, members = 0, alive = 0, c, d;
    if (id < 0 || id >= n || !w->is[id].alive) ig_fail("the wrap names no live island", id, s);
    do {
        const ig_island *I = &w->is[id];
        double lo = INFINITY, hi = -INFINITY, key;
        if (!I->alive || I->count < 1) ig_fail("an empty or dead island in the ring", id, s);
        if (w->is[I->next].prev != id) ig_fail("the next island's prev is not this one", id, s);
        if (++islands > n) ig_fail("the ring of islands does not close", id, s);
        members += I->count;
        for (c = 0, d = I->hole; d >= 0; d = I->rank[d])
            if (d >= I->slots || ig_holds(I, d) || ++c > I->slots) ig_fail("the empty slots are not a list of empty slots", id, s);
        if (c + I->count != I->slots) ig_fail("the slots are not the ghosts and the empty slots", id, s);
        for (c = 0; c < I->slots; ++c) {
            if (!ig_holds(I, c)) continue;
            lo = fmin(lo, I->v[c]), hi = fmax(hi, I->v[c]);
            if (!isfinite(I->x0[c]) || !isfinite(I->v[c])) ig_fail("a ghost's line is not finite", id, s);
            if (I->rank[c] < I->minrank || I->rank[c] > I->maxrank) ig_fail("a rank outside the island's", id, s);
            for (d = 0; d < c; ++d)
                if (ig_holds(I, d) && I->rank[d] == I->rank[c]) ig_fail("two ghosts share a rank", id, s);
        }
        if (!(hi - lo < w->threshold)) ig_fail("the velocities span T or more", id, s);
        ig_check_structures(I, id, s);
        if (!(I->next == id && I->count == 1)) {
            const ig_island *J = &w->is[I->next];
            if (ig_gap_after(w, id, s) < -1e-9 * fmax(1.0, w->length))
                ig_fail("the leading ghost is past the next island's trailing ghost", id, s);
            if (!ig_close_times(ig_meet_time(w, id, s), I->meet, ig_time_rounding(I, ig_lead(I), J, ig_trail(J), s)))
                ig_fail("the boundary time is not the meeting", id, s);
        }
        key = fmin(I->meet, it_due(&I->ends));
        if (w->heap.where[id] < 0 ? key < INFINITY : w->heap.node[w->heap.where[id]].key != key)
            ig_fail("the heap key is not the island's next event", id, s);
        id = I->next;
    } while (id != w->wrap);
    for (c = 0; c < n; ++c) alive += w->is[c].alive;
    if (members != n) ig_fail("ghosts lost or counted twice", -1, s);
    if (alive != islands) ig_fail("a live island outside the ring", -1, s);
}
#define IG_CHECKED(w, n, s) ig_check(w, n, s)
#else
#define IG_CHECKED(w, n, s) ((void)0)
#endif

/* The world's islands and heap, and the final sort's arrays. */
static void ig_release(ig_world *w, int64_t n, int64_t *order, int64_t *scratch, double *at) {
    int64_t i;
    for (i = 0; i < n; ++i) ig_free_island(&w->is[i]);
    free(order), free(scratch), free(at), free(w->is), free(w->free_ids), free(w->heap.node), free(w->heap.where);
}

/* Evolve one realization (x non-decreasing, x[n-1] <= x[0] + L; v) in place by
 * the interval `stop` under `law` (no TC time), islands from the start. The
 * island engine counts collisions, not contact predictions (contacts 0), and has
 * no guard: a law that is elastic below T cannot collapse. Work space that
 * cannot be allocated ends the call with GJ_NO_MEMORY, a tournament that breaks
 * its invariant (a bug) with GJ_FAULT, both with x and v as they were. */
static gj_result ig_evolve(int64_t n, double length, double *x, double *v, double stop, const gj_law *law) {
    gj_result result = {0, 0, GJ_OK, stop, 0.0};
    ig_world w;
    int64_t i, id, first = -1, prev = -1, out = 0, *order, *scratch;
    double *at;
    memset(&w, 0, sizeof w);
    if (n < 1 || (uint64_t)n > SIZE_MAX / (2 * sizeof(ig_island))) { /* sizes that overflow size_t */
        result.status = GJ_NO_MEMORY, result.reached = 0.0;
        return result;
    }
    w.length = length, w.threshold = ig_elastic_below(law), w.law = law;
    w.saturation = gj_saturation(law), w.steps = gj_power_steps(law->sigma);
    w.is = (ig_island *)calloc((size_t)n, sizeof(ig_island));
    w.free_ids = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    w.heap.node = (gj_node *)malloc(((size_t)n + 1) * sizeof(gj_node));
    w.heap.where = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    w.heap.arity = 2;
    order = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    scratch = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    at = (double *)malloc((size_t)n * sizeof(double));
    if (!w.is || !w.free_ids || !w.heap.node || !w.heap.where || !order || !scratch || !at) {
        free(w.is), free(w.free_ids), free(w.heap.node), free(w.heap.where), free(order), free(scratch), free(at);
        result.status = GJ_NO_MEMORY, result.reached = 0.0;
        return result;
    }
    if (setjmp(w.out_of_memory)) { /* x and v are written only at the end */
        ig_release(&w, n, order, scratch, at);
        result.status = GJ_NO_MEMORY, result.reached = 0.0;
        return result;
    }
    for (i = 0; i < n; ++i) w.free_ids[i] = n - 1 - i, w.heap.where[i] = -1;
    w.free_count = n;
    /* greedy islands in ring order, ranked by position */
    for (i = 0; i < n;) {
        const int64_t end = ig_run_end(n, v, i, w.threshold);
        ig_island *I;
        id = ig_new_island(&w);
        I = &w.is[id];
        for (I->minrank = 0; i < end; ++i) {
            I->maxrank = I->count;
            ig_push(&w, I, x[i], v[i], I->maxrank, 0.0);
        }
        if (first < 0) first = id;
        else w.is[prev].next = id, I->prev = prev;
        prev = id;
    }
    w.is[prev].next = first, w.is[first].prev = prev;
    w.wrap = prev;
    for (id = first;;) {
        ig_meet(&w, id, 0.0);
        ig_key(&w, id);
        if ((id = w.is[id].next) == first) break;
    }
    IG_CHECKED(&w, n, 0.0);
    while (w.heap.size > 0 && w.heap.node[0].key <= stop) {
        const double s = w.heap.node[0].key;
        const int64_t a = w.heap.node[0].id;
        ig_island *I = &w.is[a];
        if (it_due(&I->ends) == s) { /* an end ghost is passed, or a pair inside the tournament */
            const int64_t lead = ig_lead(I), trail = ig_trail(I);
            if (it_fire(&I->ends, ig_lines(I), s) < 0) {
                ig_release(&w, n, order, scratch, at);
                result.status = GJ_FAULT, result.reached = 0.0;
                return result;
            }
            if (ig_lead(I) != lead) ig_meet(&w, a, s);
            ig_key(&w, a);
            if (ig_trail(I) != trail) {
                ig_meet(&w, I->prev, s);
                ig_key(&w, I->prev);
            }
        } else {
            ig_boundary(&w, a, s);
        }
        IG_CHECKED(&w, n, s);
    }
    /* positions at stop, island by island from the one after the wrap; the
     * crossings left inside each island are its rank inversions */
    first = w.is[w.wrap].next;
    for (id = first;;) {
        ig_island *I = &w.is[id];
        int64_t *slots = order + out, a, m = 0;
        for (a = 0; a < I->slots; ++a)
            if (ig_holds(I, a)) slots[m++] = a, at[a] = ig_at(I, a, stop);
        ig_sort(I, slots, scratch, I->count, at);
        for (a = 0; a < I->count; ++a) x[out + a] = at[slots[a]], v[out + a] = I->v[slots[a]];
        for (a = 0; a < I->count; ++a) slots[a] = I->rank[slots[a]];
        w.collisions += ig_inversions(slots, scratch, I->count);
        out += I->count;
        if ((id = I->next) == first) break;
    }
    result.order_correction = gj_order_clamp(n, length, x);
    ig_release(&w, n, order, scratch, at);
    result.collisions = w.collisions;
    return result;
}

/* The particle-weighted mean size of the greedy islands from which the island
 * loop runs faster than the ordered one (docs/performance.md has the measurement). */
#define IG_SWITCH_SIZE 24.0

/* The ordered loop (gj_evolve) in intervals of 1, 2, 4, ... until the state's
 * islands pay (IG_SWITCH_SIZE), then the island engine for the rest of `stop`;
 * *islands_from: the time (from the start) at which the island loop took over,
 * INFINITY where it did not. */
static gj_result ig_evolve_switching(int64_t n, double length, double *x, double *v, double stop,
                                     const gj_law *law, const gj_guard *guard, double *islands_from) {
    gj_result total = {0, 0, GJ_OK, stop, 0.0}, part;
    double done = 0.0, step = 1.0;
    *islands_from = INFINITY;
    const double threshold = ig_elastic_below(law);
    while (done < stop && ig_mean_island_size(n, v, threshold) < IG_SWITCH_SIZE) {
        const double interval = fmin(step, stop - done);
        part = gj_evolve(2, n, length, x, v, NULL, interval, law, guard);
        total.collisions += part.collisions, total.contacts += part.contacts;
        total.order_correction = fmax(total.order_correction, part.order_correction);
        if (part.status != GJ_OK) {
            total.status = part.status, total.reached = done + part.reached;
            return total;
        }
        done += interval, step *= 2;
    }
    if (done < stop) {
        *islands_from = done;
        part = ig_evolve(n, length, x, v, stop - done, law);
        total.collisions += part.collisions;
        total.order_correction = fmax(total.order_correction, part.order_correction);
        if (part.status != GJ_OK) total.status = part.status, total.reached = done;
    }
    return total;
}

#endif
