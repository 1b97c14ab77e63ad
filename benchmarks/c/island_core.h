/* Exact island engine for the step restitution (sigma = inf): one realization.
 *
 * With r = 1 below |v_rel| = delta and r0 above, a contiguous run of particles
 * whose velocities span less than delta (an island) collides only elastically
 * inside, for ever: an elastic collision of equal masses swaps the velocities,
 * which is the same as two free "ghosts" passing through each other. So an
 * island is a set of free lines x_g + v_g (t - t_g); its particle at the right
 * end is its leading ghost (largest position), at the left end its trailing
 * ghost. Events:
 * - boundary: the leading ghost of an island meets the trailing ghost of the
 *   next one (a collision of the ordered picture, elastic or not);
 * - lead / trail: another ghost of the island becomes its leading (trailing)
 *   one (an elastic collision at the island's end, counted with the others).
 * After a boundary collision the ghost now at each end joins that island if
 * the span stays below delta, else it becomes an island of its own; then
 * neighbouring islands whose union spans less than delta merge.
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
 * next island's positions are compared with + L.
 */
#ifndef GRANJAX_ISLAND_CORE_H
#define GRANJAX_ISLAND_CORE_H

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "../../granjax/granular/native/granular_core.h"

typedef struct {
    double x, v, t; /* position x at time t */
    int64_t rank, island;
} ig_ghost;

typedef struct {
    int64_t *member, count, cap;
    double vmin, vmax;
    int64_t lead, trail, lead_by, trail_by; /* ghosts; *_by: the one that takes over next */
    double lead_until, trail_until, meet;   /* meet: boundary event with the next island */
    int64_t prev, next, minrank, maxrank;
    int alive;
} ig_island;

typedef struct {
    int64_t n;
    double length, delta, r0;
    ig_ghost *g;
    ig_island *is;
    int64_t islands, wrap, *free_ids, free_count;
    gj_node *heap;
    int64_t *where, size;
    int64_t collisions;
} ig_world;

static inline double ig_pos(const ig_world *w, int64_t k, double s) { return w->g[k].x + w->g[k].v * (s - w->g[k].t); }

static void ig_leader_cert(ig_world *w, int64_t id, double s) {
    ig_island *I = &w->is[id];
    const int64_t L = I->lead;
    const double xl = ig_pos(w, L, s), vl = w->g[L].v;
    double best = INFINITY;
    int64_t by = -1, c;
    for (c = 0; c < I->count; ++c) {
        const int64_t k = I->member[c];
        const double dv = w->g[k].v - vl;
        if (dv > 0) {
            double gap = xl - ig_pos(w, k, s), when = s + (gap > 0 ? gap / dv : 0.0);
            if (when < best) best = when, by = k;
        }
    }
    I->lead_until = best;
    I->lead_by = by;
}

static void ig_trailer_cert(ig_world *w, int64_t id, double s) {
    ig_island *I = &w->is[id];
    const int64_t T = I->trail;
    const double xt = ig_pos(w, T, s), vt = w->g[T].v;
    double best = INFINITY;
    int64_t by = -1, c;
    for (c = 0; c < I->count; ++c) {
        const int64_t k = I->member[c];
        const double dv = vt - w->g[k].v;
        if (dv > 0) {
            double gap = ig_pos(w, k, s) - xt, when = s + (gap > 0 ? gap / dv : 0.0);
            if (when < best) best = when, by = k;
        }
    }
    I->trail_until = best;
    I->trail_by = by;
}

/* Leading and trailing ghost of island id at time s by a scan (ties: the faster
 * leads, the slower trails), and their certificates. */
static void ig_ends(ig_world *w, int64_t id, double s) {
    ig_island *I = &w->is[id];
    int64_t c, lead = I->member[0], trail = I->member[0];
    double xl = ig_pos(w, lead, s), xt = xl;
    for (c = 1; c < I->count; ++c) {
        const int64_t k = I->member[c];
        const double x = ig_pos(w, k, s);
        if (x > xl || (x == xl && w->g[k].v > w->g[lead].v)) xl = x, lead = k;
        if (x < xt || (x == xt && w->g[k].v < w->g[trail].v)) xt = x, trail = k;
    }
    I->lead = lead;
    I->trail = trail;
    ig_leader_cert(w, id, s);
    ig_trailer_cert(w, id, s);
}

static void ig_span(ig_world *w, int64_t id) {
    ig_island *I = &w->is[id];
    int64_t c;
    I->vmin = INFINITY, I->vmax = -INFINITY;
    for (c = 0; c < I->count; ++c) {
        const double v = w->g[I->member[c]].v;
        if (v < I->vmin) I->vmin = v;
        if (v > I->vmax) I->vmax = v;
    }
}

static void ig_meet(ig_world *w, int64_t id, double s) {
    ig_island *I = &w->is[id];
    const ig_island *J = &w->is[I->next];
    const int64_t a = I->lead, b = J->trail;
    const double closing = w->g[a].v - w->g[b].v;
    double gap;
    if (I->next == id && I->count == 1) { /* one ghost on the ring */
        I->meet = INFINITY;
        return;
    }
    gap = ig_pos(w, b, s) + (id == w->wrap ? w->length : 0.0) - ig_pos(w, a, s);
    I->meet = closing > 0 ? s + (gap > 0 ? gap / closing : 0.0) : INFINITY;
}

static void ig_key(ig_world *w, int64_t id) {
    const ig_island *I = &w->is[id];
    double key = I->meet;
    if (I->lead_until < key) key = I->lead_until;
    if (I->trail_until < key) key = I->trail_until;
    gj_update(w->heap, w->where, &w->size, id, key, 2);
}

static void ig_push(ig_world *w, int64_t id, int64_t k) {
    ig_island *I = &w->is[id];
    if (I->count == I->cap) {
        I->cap = I->cap ? 2 * I->cap : 4;
        I->member = (int64_t *)realloc(I->member, (size_t)I->cap * sizeof(int64_t));
    }
    I->member[I->count++] = k;
    w->g[k].island = id;
}

static int64_t ig_new_island(ig_world *w) {
    const int64_t id = w->free_ids[--w->free_count];
    ig_island *I = &w->is[id];
    I->count = 0;
    I->alive = 1;
    I->lead_until = I->trail_until = I->meet = INFINITY;
    return id;
}

static void ig_drop_island(ig_world *w, int64_t id) {
    w->is[id].alive = 0;
    w->is[id].count = 0;
    gj_update(w->heap, w->where, &w->size, id, INFINITY, 2);
    w->free_ids[w->free_count++] = id;
}

/* Ghost k leaves island id from its right (side > 0) or left end: count the
 * members it crossed, remove it. */
static void ig_leave(ig_world *w, int64_t id, int64_t k, int side) {
    ig_island *I = &w->is[id];
    const int64_t rank = w->g[k].rank;
    int64_t c, at = -1, crossed = 0;
    for (c = 0; c < I->count; ++c) {
        const int64_t m = I->member[c];
        if (m == k) at = c;
        else crossed += side > 0 ? w->g[m].rank > rank : w->g[m].rank < rank;
    }
    w->collisions += crossed;
    I->member[at] = I->member[--I->count];
}

/* Ghost k joins island id at its right (side > 0) or left end. */
static void ig_join(ig_world *w, int64_t id, int64_t k, int side) {
    ig_island *I = &w->is[id];
    const double v = w->g[k].v;
    if (I->count == 0) {
        I->minrank = I->maxrank = 0;
        I->vmin = I->vmax = v;
    } else if (side > 0) {
        I->maxrank += 1;
    } else {
        I->minrank -= 1;
    }
    w->g[k].rank = side > 0 ? I->maxrank : I->minrank;
    if (v < I->vmin) I->vmin = v;
    if (v > I->vmax) I->vmax = v;
    ig_push(w, id, k);
}

/* A new island right of `left` in the ring order; `in_left_frame`: its ghosts
 * are in left's frame (so if the wrap was at left's right boundary, it is now
 * at the new island's). */
static int64_t ig_insert_after(ig_world *w, int64_t left, int in_left_frame) {
    const int64_t id = ig_new_island(w), right = w->is[left].next;
    w->is[id].prev = left;
    w->is[id].next = right;
    w->is[left].next = id;
    w->is[right].prev = id;
    if (w->wrap == left && in_left_frame) w->wrap = id;
    return id;
}

/* Merge island b into its left neighbour a, or a into b (the smaller moves), if
 * their union spans less than delta; returns the merged island or -1. */
static int64_t ig_merge(ig_world *w, int64_t a, int64_t b, double s) {
    ig_island *A = &w->is[a], *B = &w->is[b];
    const double lo = A->vmin < B->vmin ? A->vmin : B->vmin, hi = A->vmax > B->vmax ? A->vmax : B->vmax;
    int64_t keep, move, c, lead, trail;
    double shift;
    if (a == b || !(hi - lo < w->delta)) return -1;
    lead = B->lead;
    trail = A->trail;
    keep = A->count >= B->count ? a : b;
    move = keep == a ? b : a;
    shift = a == w->wrap ? (keep == a ? w->length : -w->length) : 0.0; /* across the wrap */
    {
        ig_island *K = &w->is[keep], *M = &w->is[move];
        const int64_t offset = keep == a ? K->maxrank + 1 - M->minrank : K->minrank - 1 - M->maxrank;
        for (c = 0; c < M->count; ++c) {
            const int64_t k = M->member[c];
            w->g[k].x += shift;
            w->g[k].rank += offset;
            ig_push(w, keep, k);
            K = &w->is[keep];
        }
        if (keep == a) K->maxrank = M->maxrank + offset;
        else K->minrank = M->minrank + offset;
        K->vmin = lo;
        K->vmax = hi;
        K->lead = lead;
        K->trail = trail;
        /* unlink `move`; the wrap stays at the union's right boundary if it was at a's or b's */
        if (keep == a) {
            K->next = M->next;
            w->is[M->next].prev = keep;
        } else {
            K->prev = M->prev;
            w->is[M->prev].next = keep;
        }
        if (w->wrap == move) w->wrap = keep;
        if (w->wrap == a && keep == b) w->wrap = w->is[b].prev; /* a's boundary moved left of the union */
        ig_drop_island(w, move);
    }
    ig_leader_cert(w, keep, s);
    ig_trailer_cert(w, keep, s);
    return keep;
}

/* Greedy merges around island id (left and right neighbours). */
static int64_t ig_merge_around(ig_world *w, int64_t id, double s) {
    for (;;) {
        int64_t m = ig_merge(w, id, w->is[id].next, s);
        if (m < 0) m = ig_merge(w, w->is[id].prev, id, s);
        if (m < 0) return id;
        id = m;
    }
}

static void ig_boundary(ig_world *w, int64_t a, double s) {
    const int64_t b = w->is[a].next, ga = w->is[a].lead, hb = w->is[b].trail;
    const double offset = a == w->wrap ? w->length : 0.0;
    const double xa = ig_pos(w, ga, s), xb = ig_pos(w, hb, s) + offset;
    const double va = w->g[ga].v, vb = w->g[hb].v;
    const double r = fabs(va - vb) < w->delta ? 1.0 : w->r0;
    int64_t in_a, in_b, ia, ib;
    ++w->collisions;
    ig_leave(w, a, ga, +1);
    ig_leave(w, b, hb, -1);
    if (r == 1.0) { /* the ghosts pass: hb now ends a, ga starts b */
        w->g[hb].x += offset;
        w->g[ga].x -= offset;
        in_a = hb, in_b = ga;
    } else {
        const double mid = xa + (xb - xa) / 2, keep = (1.0 - r) / 2, give = (1.0 + r) / 2;
        w->g[ga].x = mid, w->g[ga].t = s, w->g[ga].v = va * keep + vb * give;
        w->g[hb].x = mid - offset, w->g[hb].t = s, w->g[hb].v = vb * keep + va * give;
        in_a = ga, in_b = hb;
    }
    /* the ghost at a's right end */
    ia = a;
    if (w->is[a].count > 0) ig_span(w, a);
    if (w->is[a].count > 0 &&
        !(fmax(w->is[a].vmax, w->g[in_a].v) - fmin(w->is[a].vmin, w->g[in_a].v) < w->delta)) {
        ig_ends(w, a, s);
        ia = ig_insert_after(w, a, 1);
    }
    ig_join(w, ia, in_a, +1);
    /* the ghost at b's left end */
    ib = b;
    if (w->is[b].count > 0) ig_span(w, b);
    if (w->is[b].count > 0 &&
        !(fmax(w->is[b].vmax, w->g[in_b].v) - fmin(w->is[b].vmin, w->g[in_b].v) < w->delta)) {
        ig_ends(w, b, s);
        ib = ig_insert_after(w, w->is[b].prev, 0);
    }
    ig_join(w, ib, in_b, -1);
    ig_ends(w, ia, s);
    ig_ends(w, ib, s);
    ig_merge_around(w, ia, s);
    ig_merge_around(w, w->g[in_b].island, s);
    /* new boundary times and keys from the island left of in_a's to the one right of in_b's */
    {
        const int64_t A = w->g[in_a].island, B = w->g[in_b].island;
        const int64_t touched[4] = {w->is[A].prev, A, B, w->is[B].next};
        int t;
        for (t = 0; t < 4; ++t) {
            ig_meet(w, touched[t], s);
            ig_key(w, touched[t]);
        }
    }
}

/* Evolve one realization (x non-decreasing, x[n-1] <= x[0] + L; v) in place by
 * the interval `stop`; returns the collision count. */
static int64_t ig_evolve(int64_t n, double length, double *x, double *v, double stop, double r0, double delta) {
    ig_world w;
    int64_t i, id, *order, c, out;
    memset(&w, 0, sizeof w);
    w.n = n, w.length = length, w.delta = delta, w.r0 = r0;
    w.g = (ig_ghost *)malloc((size_t)n * sizeof(ig_ghost));
    w.is = (ig_island *)calloc((size_t)n, sizeof(ig_island));
    w.free_ids = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    w.heap = (gj_node *)malloc(((size_t)n + 1) * sizeof(gj_node));
    w.where = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    for (i = 0; i < n; ++i) {
        w.g[i].x = x[i], w.g[i].v = v[i], w.g[i].t = 0.0;
        w.free_ids[i] = n - 1 - i;
        w.where[i] = -1;
    }
    w.free_count = n;
    /* greedy islands in ring order */
    {
        int64_t first = -1, prev = -1;
        for (i = 0; i < n;) {
            id = ig_new_island(&w);
            ig_join(&w, id, i, +1);
            for (++i; i < n && fmax(w.is[id].vmax, v[i]) - fmin(w.is[id].vmin, v[i]) < delta; ++i)
                ig_join(&w, id, i, +1);
            if (first < 0) first = id;
            else w.is[prev].next = id, w.is[id].prev = prev;
            prev = id;
        }
        w.is[prev].next = first, w.is[first].prev = prev;
        w.wrap = prev;
    }
    for (id = 0; id < n; ++id)
        if (w.is[id].alive) ig_ends(&w, id, 0.0);
    for (id = 0; id < n; ++id)
        if (w.is[id].alive) {
            ig_meet(&w, id, 0.0);
            ig_key(&w, id);
        }
    while (w.size > 0 && w.heap[0].key <= stop) {
        const double s = w.heap[0].key;
        const int64_t a = w.heap[0].id;
        ig_island *I = &w.is[a];
        if (I->lead_until == s) {
            I->lead = I->lead_by;
            ig_leader_cert(&w, a, s);
            ig_meet(&w, a, s);
            ig_key(&w, a);
        } else if (I->trail_until == s) {
            I->trail = I->trail_by;
            ig_trailer_cert(&w, a, s);
            ig_key(&w, a);
            ig_meet(&w, I->prev, s);
            ig_key(&w, I->prev);
        } else {
            ig_boundary(&w, a, s);
        }
    }
    /* positions at stop, island by island from the one after the wrap; the
     * crossings left inside each island are its rank inversions */
    order = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    out = 0;
    id = w.is[w.wrap].next;
    do {
        ig_island *I = &w.is[id];
        int64_t a, b;
        for (c = 0; c < I->count; ++c) order[out + c] = I->member[c];
        /* insertion sort by position at stop (ties: velocity); each swap of two
         * ranks out of order is one remaining crossing */
        for (a = 1; a < I->count; ++a) {
            const int64_t k = order[out + a];
            const double xk = ig_pos(&w, k, stop);
            for (b = a; b > 0; --b) {
                const int64_t m = order[out + b - 1];
                const double xm = ig_pos(&w, m, stop);
                if (xm < xk || (xm == xk && w.g[m].v <= w.g[k].v)) break;
                order[out + b] = m;
            }
            order[out + b] = k;
        }
        for (a = 0; a < I->count; ++a)
            for (b = a + 1; b < I->count; ++b) w.collisions += w.g[order[out + a]].rank > w.g[order[out + b]].rank;
        out += I->count;
        id = I->next;
    } while (id != w.is[w.wrap].next);
    for (i = 0; i < n; ++i) {
        const double at = ig_pos(&w, order[i], stop);
        x[i] = i > 0 && at < x[i - 1] ? x[i - 1] : at;
        v[i] = w.g[order[i]].v;
    }
    for (i = 0; i < n; ++i) free(w.is[i].member);
    free(order), free(w.g), free(w.is), free(w.free_ids), free(w.heap), free(w.where);
    return w.collisions;
}

#endif
