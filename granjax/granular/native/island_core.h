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
 * - lead / trail: another ghost of the island becomes its leading (trailing)
 *   one (an elastic collision at the island's end).
 * After a boundary collision the ghost now at each end joins that island if
 * the span stays below T, else it becomes an island of its own; then
 * neighbouring islands whose union spans less than T merge.
 *
 * Collisions are counted exactly: a boundary collision is one; a collision
 * inside an island is a crossing of two of its ghosts. Each ghost carries a
 * rank, ordered as the positions of each pair of members at the start of their
 * co-membership (members join only at the ends, beyond every other member), so
 * a ghost leaving from the right end crossed exactly the members ranked above
 * it, and at the end of the call the remaining crossings are the inversions
 * between rank order and position order.
 *
 * Positions are unwrapped in one frame from the first island to the last; the
 * ring's wrap lies at the right boundary of island `wrap`, across which the
 * next island's positions are compared with + L. Each island holds its ghosts
 * as arrays (x0, v, rank), so that its scans are contiguous.
 */
#ifndef GRANJAX_ISLAND_CORE_H
#define GRANJAX_ISLAND_CORE_H

#include <math.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "granular_core.h"

typedef struct {
    double *x0, *v;
    int64_t *rank, count, cap;
    double vmin, vmax;
    int64_t lead, trail, lead_by, trail_by; /* slots; *_by: the one that takes over next (-1: none) */
    double lead_until, trail_until, meet;   /* meet: boundary event with the next island */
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

static inline double ig_at(const ig_island *I, int64_t c, double s) { return I->x0[c] + I->v[c] * s; }

/* Ghost a is ahead of ghost b of island I at time s, in the order of the ring
 * just after s. Comoving co-members never cross, so their order is the one
 * they had when they became co-members: their ranks (positions that agree in
 * exact arithmetic can differ by rounding, e.g. after a shift by L across the
 * wrap). Others by position, then velocity (at one point the faster one is
 * ahead once they part). xa, xb: their positions at s. */
static inline int ig_ahead(const ig_island *I, int64_t a, double xa, int64_t b, double xb) {
    const int comoving = I->v[a] == I->v[b];
    if (xa < xb) return comoving && I->rank[a] > I->rank[b];
    if (xa > xb) return !comoving || I->rank[a] > I->rank[b];
    return comoving ? I->rank[a] > I->rank[b] : I->v[a] > I->v[b];
}

/* The member of I, over slots [from, to), that first passes its end ghost g
 * after time s, if earlier than *until (then *until, *by): one that overtakes
 * g from behind (side > 0, g leading: faster) or falls behind it (side < 0,
 * g trailing: slower). Of several at one instant the first slot is named; the
 * faster of two at one point takes over at gap 0 at that instant, and a
 * comoving one beyond by rank when the end is handed over (ig_beyond_twin).
 * Times compare as gap / closing by cross-multiplication. */
static void ig_passing(const ig_island *I, int64_t from, int64_t to, int64_t g, double s, int side, double *until,
                       int64_t *by) {
    const double x = ig_at(I, g, s), v = I->v[g];
    double gap_best = 1.0, dv_best = 0.0; /* gap / dv = inf */
    int64_t c, best = -1;
    for (c = from; c < to; ++c) {
        const double dv = side > 0 ? I->v[c] - v : v - I->v[c];
        if (dv > 0) {
            const double gap = fmax(side > 0 ? x - ig_at(I, c, s) : ig_at(I, c, s) - x, 0.0);
            if (gap * dv_best < gap_best * dv) gap_best = gap, dv_best = dv, best = c;
        }
    }
    if (best >= 0 && s + gap_best / dv_best < *until) *until = s + gap_best / dv_best, *by = best;
}

/* The end ghost (side > 0: leading) that slot g hands over to: the member
 * comoving with g that ig_ahead puts at that end, by rank (g itself, unless a
 * copy of g, or a comoving ghost whose position differs by rounding, is
 * beyond it). */
static int64_t ig_beyond_twin(const ig_island *I, int64_t g, int side) {
    int64_t c, end = g;
    for (c = 0; c < I->count; ++c)
        if (I->v[c] == I->v[g] && (side > 0 ? I->rank[c] > I->rank[end] : I->rank[c] < I->rank[end])) end = c;
    return end;
}

static void ig_lead_cert(ig_island *I, double s) {
    I->lead_until = INFINITY, I->lead_by = -1;
    ig_passing(I, 0, I->count, I->lead, s, +1, &I->lead_until, &I->lead_by);
}

static void ig_trail_cert(ig_island *I, double s) {
    I->trail_until = INFINITY, I->trail_by = -1;
    ig_passing(I, 0, I->count, I->trail, s, -1, &I->trail_until, &I->trail_by);
}

/* The leading ghost at time s by a scan (ig_ahead). */
static void ig_find_lead(ig_island *I, double s) {
    int64_t c, lead = 0;
    double xl = ig_at(I, 0, s);
    for (c = 1; c < I->count; ++c) {
        const double x = ig_at(I, c, s);
        if (ig_ahead(I, c, x, lead, xl)) xl = x, lead = c;
    }
    I->lead = lead;
}

/* The trailing ghost at time s by a scan. */
static void ig_find_trail(ig_island *I, double s) {
    int64_t c, trail = 0;
    double xt = ig_at(I, 0, s);
    for (c = 1; c < I->count; ++c) {
        const double x = ig_at(I, c, s);
        if (ig_ahead(I, trail, xt, c, x)) xt = x, trail = c;
    }
    I->trail = trail;
}

static void ig_span(ig_island *I) {
    int64_t c;
    double lo = I->v[0], hi = I->v[0];
    for (c = 1; c < I->count; ++c) lo = fmin(lo, I->v[c]), hi = fmax(hi, I->v[c]);
    I->vmin = lo, I->vmax = hi;
}

/* The gap at time s from island id's leading ghost to the next island's trailing one. */
static double ig_gap_after(const ig_world *w, int64_t id, double s) {
    const ig_island *I = &w->is[id], *J = &w->is[I->next];
    return ig_at(J, J->trail, s) + (id == w->wrap ? w->length : 0.0) - ig_at(I, I->lead, s);
}

/* When island id's leading ghost meets the next island's trailing ghost, seen at time s. */
static double ig_meet_time(const ig_world *w, int64_t id, double s) {
    const ig_island *I = &w->is[id], *J = &w->is[I->next];
    const double closing = I->v[I->lead] - J->v[J->trail];
    if (I->next == id && I->count == 1) return INFINITY; /* one ghost on the ring */
    return closing > 0 ? s + fmax(ig_gap_after(w, id, s), 0.0) / closing : INFINITY;
}

static void ig_meet(ig_world *w, int64_t id, double s) { w->is[id].meet = ig_meet_time(w, id, s); }

static void ig_key(ig_world *w, int64_t id) {
    const ig_island *I = &w->is[id];
    double key = I->meet;
    if (I->lead_until < key) key = I->lead_until;
    if (I->trail_until < key) key = I->trail_until;
    gj_update(&w->heap, id, key);
}

static int64_t ig_push(ig_world *w, ig_island *I, double x0, double v, int64_t rank) {
    if (I->count == I->cap) {
        const int64_t cap = I->cap ? 2 * I->cap : 4;
        double *x0s = (double *)realloc(I->x0, (size_t)cap * sizeof(double));
        double *vs = x0s ? (double *)realloc(I->v, (size_t)cap * sizeof(double)) : NULL;
        int64_t *ranks = vs ? (int64_t *)realloc(I->rank, (size_t)cap * sizeof(int64_t)) : NULL;
        if (x0s) I->x0 = x0s;
        if (vs) I->v = vs;
        if (!ranks) longjmp(w->out_of_memory, 1);
        I->rank = ranks, I->cap = cap;
    }
    I->x0[I->count] = x0, I->v[I->count] = v, I->rank[I->count] = rank;
    return I->count++;
}

/* Slot c leaves: the last slot moves into it; slot fields that named the last follow it. */
static void ig_remove(ig_island *I, int64_t c) {
    const int64_t last = --I->count;
    I->x0[c] = I->x0[last], I->v[c] = I->v[last], I->rank[c] = I->rank[last];
    if (I->lead == last) I->lead = c;
    if (I->trail == last) I->trail = c;
    if (I->lead_by == last) I->lead_by = c;
    if (I->trail_by == last) I->trail_by = c;
}

/* Members of I a ghost of rank r leaving from the right end (side > 0) or the
 * left end crossed. */
static int64_t ig_crossed(const ig_island *I, int64_t r, int side) {
    int64_t c, crossed = 0;
    if (side > 0)
        for (c = 0; c < I->count; ++c) crossed += I->rank[c] > r;
    else
        for (c = 0; c < I->count; ++c) crossed += I->rank[c] < r;
    return crossed;
}

static int64_t ig_new_island(ig_world *w) {
    const int64_t id = w->free_ids[--w->free_count];
    ig_island *I = &w->is[id];
    I->count = 0, I->alive = 1;
    I->lead = I->trail = 0, I->lead_by = I->trail_by = -1;
    I->lead_until = I->trail_until = I->meet = INFINITY;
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

/* Merge the adjacent islands a (left) and b if their union spans less than
 * T; the smaller moves into the larger. Returns the union, or -1. */
static int64_t ig_merge(ig_world *w, int64_t a, int64_t b, double s) {
    ig_island *A = &w->is[a], *B = &w->is[b];
    const double lo = fmin(A->vmin, B->vmin), hi = fmax(A->vmax, B->vmax);
    int64_t keep, move, c, base;
    double shift;
    ig_island *K, *M;
    if (a == b || !(hi - lo < w->threshold)) return -1;
    keep = A->count >= B->count ? a : b;
    move = keep == a ? b : a;
    shift = a == w->wrap ? (keep == a ? w->length : -w->length) : 0.0; /* across the wrap */
    K = &w->is[keep], M = &w->is[move];
    base = K->count;
    {
        const int64_t offset = keep == a ? K->maxrank + 1 - M->minrank : K->minrank - 1 - M->maxrank;
        for (c = 0; c < M->count; ++c) ig_push(w, K, M->x0[c] + shift, M->v[c], M->rank[c] + offset);
        if (keep == a) K->maxrank = M->maxrank + offset;
        else K->minrank = M->minrank + offset;
    }
    K->vmin = lo, K->vmax = hi;
    /* the union leads with b's leading ghost and trails with a's trailing one;
     * the certificates come from the island's own members and a scan of the other's */
    if (keep == a) {
        const int64_t lead = base + M->lead, lead_by = M->lead_by;
        const double lead_until = M->lead_until;
        K->lead = lead;
        K->lead_until = lead_until, K->lead_by = lead_by >= 0 ? base + lead_by : -1;
        ig_passing(K, 0, base, lead, s, +1, &K->lead_until, &K->lead_by);
        ig_passing(K, base, K->count, K->trail, s, -1, &K->trail_until, &K->trail_by);
        K->next = M->next, w->is[M->next].prev = keep;
    } else {
        const int64_t trail = base + M->trail, trail_by = M->trail_by;
        const double trail_until = M->trail_until;
        K->trail = trail;
        K->trail_until = trail_until, K->trail_by = trail_by >= 0 ? base + trail_by : -1;
        ig_passing(K, 0, base, trail, s, -1, &K->trail_until, &K->trail_by);
        ig_passing(K, base, K->count, K->lead, s, +1, &K->lead_until, &K->lead_by);
        K->prev = M->prev, w->is[M->prev].next = keep;
    }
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

/* Ghost (x0, v) arrives at the right end (side > 0) or the left end of island
 * id, whose end ghost has just left (`left_v`: its velocity) at time s. Returns
 * the island that holds it: id, or a new one next to id. */
static int64_t ig_arrive(ig_world *w, int64_t id, double x0, double v, double left_v, int side, double s) {
    ig_island *I = &w->is[id];
    int64_t slot, other;
    if (I->count == 0) {
        ig_push(w, I, x0, v, 0);
        I->minrank = I->maxrank = 0, I->vmin = I->vmax = v;
        I->lead = I->trail = 0, I->lead_by = I->trail_by = -1, I->lead_until = I->trail_until = INFINITY;
        return id;
    }
    if (left_v <= I->vmin || left_v >= I->vmax) ig_span(I);
    if (!(fmax(I->vmax, v) - fmin(I->vmin, v) < w->threshold)) {
        /* it starts an island of its own; id's end is found again */
        const int64_t own = ig_insert_after(w, side > 0 ? id : w->is[id].prev, side > 0);
        if (side > 0) {
            ig_find_lead(&w->is[id], s);
            ig_lead_cert(&w->is[id], s);
        } else {
            ig_find_trail(&w->is[id], s);
            ig_trail_cert(&w->is[id], s);
        }
        I = &w->is[id];
        if (side > 0 && I->trail_by < 0 && I->trail_until < INFINITY) ig_trail_cert(I, s);
        if (side < 0 && I->lead_by < 0 && I->lead_until < INFINITY) ig_lead_cert(I, s);
        return ig_arrive(w, own, x0, v, v, side, s);
    }
    I->vmin = fmin(I->vmin, v), I->vmax = fmax(I->vmax, v);
    if (side > 0) {
        slot = ig_push(w, I, x0, v, ++I->maxrank);
        I->lead = slot;
        ig_lead_cert(I, s);
        other = I->trail;
        if (I->trail_by < 0 && I->trail_until < INFINITY) ig_trail_cert(I, s);
        else ig_passing(I, slot, slot + 1, other, s, -1, &I->trail_until, &I->trail_by);
    } else {
        slot = ig_push(w, I, x0, v, --I->minrank);
        I->trail = slot;
        ig_trail_cert(I, s);
        other = I->lead;
        if (I->lead_by < 0 && I->lead_until < INFINITY) ig_lead_cert(I, s);
        else ig_passing(I, slot, slot + 1, other, s, +1, &I->lead_until, &I->lead_by);
    }
    return id;
}

static void ig_boundary(ig_world *w, int64_t a, double s) {
    const int64_t b = w->is[a].next;
    ig_island *A = &w->is[a], *B = &w->is[b];
    const int64_t ga = A->lead, hb = B->trail;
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
    /* both leave; a certificate that named one of them is void (on a ring of one
     * island the second arrival below sets its trailing ghost again) */
    if (a == b) {
        const int64_t ra = A->rank[ga], rb = A->rank[hb];
        w->collisions += ig_crossed(A, ra, +1) + ig_crossed(A, rb, -1) - (ra < rb); /* their own pair once */
        ig_remove(A, ga > hb ? ga : hb);
        ig_remove(A, ga > hb ? hb : ga);
        A->lead_by = A->trail_by = -1;
        A->lead_until = A->trail_until = INFINITY;
    } else {
        /* ghosts that meet at one point in exact arithmetic differ by rounding, so
         * an island's other end can be the leaving ghost too: it is found again */
        const int a_trail_leaves = A->trail == ga, b_lead_leaves = B->lead == hb;
        w->collisions += ig_crossed(A, A->rank[ga], +1) + ig_crossed(B, B->rank[hb], -1);
        if (A->trail_by == ga) A->trail_by = -1;
        if (B->lead_by == hb) B->lead_by = -1;
        ig_remove(A, ga);
        ig_remove(B, hb);
        if (a_trail_leaves && A->count > 0) ig_find_trail(A, s), ig_trail_cert(A, s);
        if (b_lead_leaves && B->count > 0) ig_find_lead(B, s), ig_lead_cert(B, s);
    }
    ia = ig_arrive(w, a, in_a_x0, in_a_v, va, +1, s);
    ib = ig_arrive(w, b, in_b_x0, in_b_v, vb, -1, s);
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
 * (ig_ahead, trailing first), at[slot]: the slot's position; tmp: m slots. */
static void ig_sort(const ig_island *I, int64_t *idx, int64_t *tmp, int64_t m, const double *at) {
    int64_t width, i;
    for (width = 1; width < m; width *= 2) {
        for (i = 0; i < m; i += 2 * width) {
            const int64_t mid = i + width < m ? i + width : m, hi = i + 2 * width < m ? i + 2 * width : m;
            int64_t a = i, b = mid, k = i;
            while (a < mid && b < hi) {
                tmp[k++] = ig_ahead(I, idx[a], at[idx[a]], idx[b], at[idx[b]]) ? idx[b++] : idx[a++];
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

static int ig_same_time(double a, double b) { return ig_close_times(a, b, 0.0); }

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

/* Ghost a is ahead of ghost b of island I just after time s, with positions that agree
 * to rounding (ig_gap_rounding) taken as one point: ghosts that meet at s in exact
 * arithmetic differ by rounding there. */
static int ig_ahead_after(const ig_island *I, int64_t a, int64_t b, double s) {
    const double xa = ig_at(I, a, s), xb = ig_at(I, b, s);
    return ig_ahead(I, a, fabs(xa - xb) <= ig_gap_rounding(I, a, I, b, s) ? xb : xa, b, xb);
}

/* Every invariant of the world at time s, by scans (the debug build, -DIG_CHECK): the
 * islands form one ring holding the n ghosts once each; an island's velocities span less
 * than T inside its stored span; ranks are distinct within [minrank, maxrank]; the leading
 * (trailing) ghost is ahead of (behind) every other member, unless its hand-over is due at
 * s to rounding (events at one time run one by one); each certificate and boundary
 * time is the one a fresh scan gives; islands keep their ring order; each live island's
 * heap key is its next event, and no other island is live. */
static void ig_check(const ig_world *w, int64_t n, double s) {
    int64_t id = w->wrap, islands = 0, members = 0, alive = 0, c, d;
    if (id < 0 || id >= n || !w->is[id].alive) ig_fail("the wrap names no live island", id, s);
    do {
        const ig_island *I = &w->is[id];
        double lo = INFINITY, hi = -INFINITY, until, key;
        int64_t by;
        if (!I->alive || I->count < 1) ig_fail("an empty or dead island in the ring", id, s);
        if (w->is[I->next].prev != id) ig_fail("the next island's prev is not this one", id, s);
        if (++islands > n) ig_fail("the ring of islands does not close", id, s);
        members += I->count;
        for (c = 0; c < I->count; ++c) {
            lo = fmin(lo, I->v[c]), hi = fmax(hi, I->v[c]);
            if (!isfinite(I->x0[c]) || !isfinite(I->v[c])) ig_fail("a ghost's line is not finite", id, s);
            if (I->rank[c] < I->minrank || I->rank[c] > I->maxrank) ig_fail("a rank outside the island's", id, s);
            for (d = 0; d < c; ++d)
                if (I->rank[d] == I->rank[c]) ig_fail("two ghosts share a rank", id, s);
            if (!ig_same_time(I->lead_until, s) && c != I->lead && ig_ahead_after(I, c, I->lead, s))
                ig_fail("a ghost is ahead of the leading one", id, s);
            if (!ig_same_time(I->trail_until, s) && c != I->trail && ig_ahead_after(I, I->trail, c, s))
                ig_fail("a ghost is behind the trailing one", id, s);
        }
        if (!(hi - lo < w->threshold)) ig_fail("the velocities span T or more", id, s);
        if (I->vmin > lo || I->vmax < hi) ig_fail("the stored span misses a ghost", id, s);
        until = INFINITY, by = -1;
        ig_passing(I, 0, I->count, I->lead, s, +1, &until, &by);
        if (!ig_close_times(until, I->lead_until, by < 0 ? 0.0 : ig_time_rounding(I, I->lead, I, by, s)))
            ig_fail("the leading certificate is not the next overtaking", id, s);
        until = INFINITY, by = -1;
        ig_passing(I, 0, I->count, I->trail, s, -1, &until, &by);
        if (!ig_close_times(until, I->trail_until, by < 0 ? 0.0 : ig_time_rounding(I, I->trail, I, by, s)))
            ig_fail("the trailing certificate is not the next one", id, s);
        if (!(I->next == id && I->count == 1)) {
            const ig_island *J = &w->is[I->next];
            if (ig_gap_after(w, id, s) < -1e-9 * fmax(1.0, w->length))
                ig_fail("the leading ghost is past the next island's trailing ghost", id, s);
            if (!ig_close_times(ig_meet_time(w, id, s), I->meet, ig_time_rounding(I, I->lead, J, J->trail, s)))
                ig_fail("the boundary time is not the meeting", id, s);
        }
        key = fmin(I->meet, fmin(I->lead_until, I->trail_until));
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

/* Evolve one realization (x non-decreasing, x[n-1] <= x[0] + L; v) in place by
 * the interval `stop` under `law` (no TC time), islands from the start. The
 * island engine counts collisions, not contact predictions (contacts 0), and has
 * no guard: a law that is elastic below T cannot collapse. Work space that
 * cannot be allocated ends the call with GJ_NO_MEMORY before x and v are read. */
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
        for (i = 0; i < n; ++i) free(w.is[i].x0), free(w.is[i].v), free(w.is[i].rank);
        free(order), free(scratch), free(at), free(w.is), free(w.free_ids), free(w.heap.node), free(w.heap.where);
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
        for (; i < end; ++i) ig_push(&w, I, x[i], v[i], I->count);
        ig_span(I);
        I->minrank = 0, I->maxrank = I->count - 1;
        ig_find_lead(I, 0.0), ig_find_trail(I, 0.0);
        ig_lead_cert(I, 0.0), ig_trail_cert(I, 0.0);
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
        if (I->lead_until == s) {
            I->lead = ig_beyond_twin(I, I->lead_by, +1);
            ig_lead_cert(I, s);
            ig_meet(&w, a, s);
            ig_key(&w, a);
        } else if (I->trail_until == s) {
            I->trail = ig_beyond_twin(I, I->trail_by, -1);
            ig_trail_cert(I, s);
            ig_key(&w, a);
            ig_meet(&w, I->prev, s);
            ig_key(&w, I->prev);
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
        int64_t *slots = order + out, a;
        for (a = 0; a < I->count; ++a) slots[a] = a, at[a] = ig_at(I, a, stop);
        ig_sort(I, slots, scratch, I->count, at);
        for (a = 0; a < I->count; ++a) x[out + a] = at[slots[a]], v[out + a] = I->v[slots[a]];
        for (a = 0; a < I->count; ++a) slots[a] = I->rank[slots[a]];
        w.collisions += ig_inversions(slots, scratch, I->count);
        out += I->count;
        if ((id = I->next) == first) break;
    }
    result.order_correction = gj_order_clamp(n, length, x);
    for (i = 0; i < n; ++i) free(w.is[i].x0), free(w.is[i].v), free(w.is[i].rank);
    free(order), free(scratch), free(at), free(w.is), free(w.free_ids), free(w.heap.node), free(w.heap.where);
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
