/* The two structures of an island (island_core.h) that answer its questions in
 * O(log m) for m ghosts:
 *
 * - a kinetic tournament over the island's slots for its end ghosts. Ghost c
 *   is the free line x0[c] + v[c] s (s: time since the start of the call).
 *   Every node holds, for each end (side +1: the leading end, -1: the
 *   trailing end), the ghost of its subtree that is beyond the others at that
 *   end, and the time at which the other child's end ghost passes it (its
 *   certificate); the root holds the island's leading and trailing ghosts.
 *   A certificate that falls due swaps its node's winner; a ghost that joins
 *   or leaves updates its leaf's path. Every node also holds the velocity span
 *   of its subtree.
 * - a Fenwick tree of the members' ranks, for the number of members ranked
 *   above (or below) a rank: the crossings of a ghost that leaves an end.
 *
 * Both grow by doubling; a failed allocation returns -1 and leaves the
 * structure as it was.
 */
#ifndef GRANJAX_ISLAND_TREE_H
#define GRANJAX_ISLAND_TREE_H

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* An island's ghosts: lines x0 + v s, ranks ordering comoving co-members. */
typedef struct {
    const double *x0, *v;
    const int64_t *rank;
} it_lines;

static inline double it_at(it_lines g, int64_t c, double s) { return g.x0[c] + g.v[c] * s; }

/* fmin and fmax of numbers that are never NaN, inline. */
static inline double it_min(double a, double b) { return b < a ? b : a; }
static inline double it_max(double a, double b) { return b > a ? b : a; }

/* Ghost a is ahead of ghost b at time s, in the order of the ring just after s.
 * Comoving co-members never cross, so their order is the one they had when they
 * became co-members: their ranks (positions that agree in exact arithmetic can
 * differ by rounding, e.g. after a shift by L across the wrap). Others by
 * position, then velocity (at one point the faster one is ahead once they part).
 * xa, xb: their positions at s. */
static inline int it_ahead(it_lines g, int64_t a, double xa, int64_t b, double xb) {
    const int comoving = g.v[a] == g.v[b];
    if (xa < xb) return comoving && g.rank[a] > g.rank[b];
    if (xa > xb) return !comoving || g.rank[a] > g.rank[b];
    return comoving ? g.rank[a] > g.rank[b] : g.v[a] > g.v[b];
}

/* Ghost a is beyond ghost b at the side's end (side > 0: ahead, < 0: behind) at time s. */
static inline int it_beyond(it_lines g, int side, int64_t a, int64_t b, double s) {
    const double xa = it_at(g, a, s), xb = it_at(g, b, s);
    return side > 0 ? it_ahead(g, a, xa, b, xb) : it_ahead(g, b, xb, a, xa);
}

/* When ghost c passes the end ghost e beyond it (side > 0: overtakes it from
 * behind; < 0: falls behind it), seen at time s: gap / closing speed, a gap
 * below 0 by rounding taken as 0; inf where c does not close in. */
static inline double it_passing_time(it_lines g, int side, int64_t e, int64_t c, double s) {
    const double closing = side > 0 ? g.v[c] - g.v[e] : g.v[e] - g.v[c];
    double gap;
    if (!(closing > 0)) return INFINITY;
    gap = side > 0 ? it_at(g, e, s) - it_at(g, c, s) : it_at(g, c, s) - it_at(g, e, s);
    return s + (gap > 0 ? gap : 0.0) / closing;
}

typedef struct {
    int64_t end[2];  /* [side > 0]: the subtree's ghost beyond the others at that end (-1: none) */
    double pass[2];  /* when the other child's end ghost passes end[side > 0] */
    double due;      /* the earliest certificate of the subtree */
    double vmin, vmax;
} it_node;

/* Leaves cap .. 2 cap - 1 are the slots 0 .. cap - 1; node u has children 2u, 2u + 1;
 * room: the leaves allocated (an island that starts over keeps them). */
typedef struct {
    it_node *node;
    int64_t cap, room;
} it_tree;

static inline int64_t it_end(const it_tree *t, int side) { return t->node[1].end[side > 0]; }
static inline double it_due(const it_tree *t) { return t->node[1].due; }

/* A node of no ghost. */
static void it_empty(it_node *node) {
    node->end[0] = node->end[1] = -1;
    node->pass[0] = node->pass[1] = node->due = node->vmin = INFINITY, node->vmax = -INFINITY;
}

static void it_leaf(it_tree *t, it_lines g, int64_t slot, int present) {
    it_node *leaf = &t->node[t->cap + slot];
    it_empty(leaf);
    if (present) leaf->end[0] = leaf->end[1] = slot, leaf->vmin = leaf->vmax = g.v[slot];
}

/* Node u from its children at time s, for the ends in `sides` (bit 1: the
 * leading end, bit 0: the trailing end; the others are as they were); `swap` (a
 * side, or 0): that side's certificate is due at s, so its end ghost is the
 * other child's. */
static void it_pull(it_tree *t, it_lines g, int64_t u, double s, int sides, int swap) {
    it_node *node = &t->node[u];
    const it_node *l = &t->node[2 * u], *r = &t->node[2 * u + 1];
    int side;
    for (side = -1; side <= 1; side += 2) {
        const int k = side > 0;
        const int64_t a = l->end[k], b = r->end[k];
        int64_t beyond;
        if (!(sides >> k & 1)) continue;
        if (a < 0 || b < 0) {
            node->end[k] = a < 0 ? b : a, node->pass[k] = INFINITY;
            continue;
        }
        if (side == swap) beyond = node->end[k] == a ? b : a;
        else beyond = it_beyond(g, side, a, b, s) ? a : b;
        node->end[k] = beyond;
        node->pass[k] = it_passing_time(g, side, beyond, beyond == a ? b : a, s);
    }
    node->vmin = it_min(l->vmin, r->vmin), node->vmax = it_max(l->vmax, r->vmax);
    node->due = it_min(it_min(node->pass[0], node->pass[1]), it_min(l->due, r->due));
}

/* Nodes u, u / 2, ..., 1 after a change below u at time s (it_pull's sides and
 * swap at u): an ancestor compares again an end whose ghost changed or is
 * `slot` (a slot whose line changed, or -1), and the walk stops where nothing
 * changes. */
static void it_update(it_tree *t, it_lines g, int64_t u, double s, int sides, int swap, int64_t slot) {
    for (; u >= 1; u /= 2, swap = 0) {
        const it_node before = t->node[u];
        const it_node *node = &t->node[u];
        it_pull(t, g, u, s, sides, swap);
        sides = (node->end[0] != before.end[0] || node->end[0] == slot) |
                (node->end[1] != before.end[1] || node->end[1] == slot) << 1;
        if (!sides && node->due == before.due && node->vmin == before.vmin && node->vmax == before.vmax) return;
    }
}

/* Slot `slot` now holds a ghost (present) or none, at time s. */
static void it_set(it_tree *t, it_lines g, int64_t slot, int present, double s) {
    it_leaf(t, g, slot, present);
    it_update(t, g, (t->cap + slot) / 2, s, 3, 0, slot);
}

/* Twice the leaves at time s: the tree becomes the new root's left subtree (node
 * u at depth d moves to u + 2^d, so every certificate stays), the right one
 * empty; -1 when it cannot grow. */
static int it_double(it_tree *t, it_lines g, double s) {
    const int64_t cap = t->cap;
    int64_t width, u;
    if (2 * cap > t->room) {
        it_node *node = (it_node *)realloc(t->node, 4 * (size_t)cap * sizeof(it_node));
        if (!node) return -1;
        t->node = node, t->room = 2 * cap;
    }
    for (width = cap; width >= 1; width /= 2) /* depth by depth from the leaves, each to its new place */
        memmove(&t->node[2 * width], &t->node[width], (size_t)width * sizeof(it_node));
    for (width = 1; width <= cap; width *= 2)
        for (u = 3 * width; u < 4 * width; ++u) it_empty(&t->node[u]);
    t->cap = 2 * cap;
    it_pull(t, g, 1, s, 3, 0);
    return 0;
}

/* The tree of slot 0 alone (a fresh island's first ghost) at time s; -1 when
 * it cannot be allocated, and it is as it was. */
static int it_start(it_tree *t, it_lines g, double s) {
    if (!t->room) {
        it_node *node = (it_node *)malloc(4 * sizeof(it_node));
        if (!node) return -1;
        t->node = node, t->room = 2;
    }
    t->cap = 2;
    it_leaf(t, g, 0, 1), it_leaf(t, g, 1, 0);
    it_pull(t, g, 1, s, 3, 0);
    return 0;
}

/* Empty slot `slot` (at most cap: a full tree doubles) takes a ghost at time s;
 * -1 when the tree cannot grow, and it is as it was. */
static int it_push(it_tree *t, it_lines g, int64_t slot, double s) {
    if (slot == t->cap && it_double(t, g, s) < 0) return -1;
    it_set(t, g, slot, 1, s);
    return 0;
}

/* An empty tree, keeping its room. */
static void it_clear(it_tree *t) {
    if (t->room) t->cap = 2, t->node[1].end[0] = t->node[1].end[1] = -1;
}

/* The certificate due at s = it_due(t): its node (the deepest first, so that a
 * node compares its children's current ends) swaps that end. -1 where the due
 * times lead to a node with no certificate due at s: a broken tree, which would
 * otherwise fall due at s for ever. */
static int it_fire(it_tree *t, it_lines g, double s) {
    int64_t u = 1;
    for (;;) {
        if (2 * u < t->cap && t->node[2 * u].due == s) u = 2 * u;
        else if (2 * u + 1 < t->cap && t->node[2 * u + 1].due == s) u = 2 * u + 1;
        else break;
    }
    if (t->node[u].pass[1] == s) it_update(t, g, u, s, 2, +1, -1);
    else if (t->node[u].pass[0] == s) it_update(t, g, u, s, 1, -1, -1);
    else return -1;
    return 0;
}

/* Members counted by rank: a Fenwick tree over ranks origin .. origin + size - 1. */
typedef struct {
    int64_t *sum, origin, size, total;
} it_ranks;

/* `count` more members of rank `rank`. A rank outside the counter (a broken
 * invariant, which the debug build's checker names) changes nothing, so that
 * every walk ends. */
static void it_ranks_add(it_ranks *q, int64_t rank, int64_t count) {
    int64_t i = rank - q->origin + 1;
    if (i < 1 || i > q->size) return;
    for (; i <= q->size; i += i & -i) q->sum[i - 1] += count;
    q->total += count;
}

/* Members ranked below `rank`. */
static int64_t it_ranks_below(const it_ranks *q, int64_t rank) {
    int64_t i, below = 0;
    for (i = rank - q->origin < q->size ? rank - q->origin : q->size; i > 0; i -= i & -i) below += q->sum[i - 1];
    return below;
}

/* Members ranked above `rank` (a member's own rank counted in neither). */
static int64_t it_ranks_above(const it_ranks *q, int64_t rank) {
    return q->total - it_ranks_below(q, rank + 1);
}

/* Room for ranks lo .. hi, which hold every member, keeping the counts: a
 * counter that grows takes each rank's count from its own sums. -1 if it
 * cannot grow, and it is as it was. */
static int it_ranks_cover(it_ranks *q, int64_t lo, int64_t hi) {
    int64_t size = q->size ? q->size : 16, origin, i, j, *sum;
    if (q->size && lo >= q->origin && hi < q->origin + q->size) return 0;
    while (size < 2 * (hi - lo + 1)) size *= 2;
    sum = (int64_t *)calloc((size_t)size, sizeof(int64_t));
    if (!sum) return -1;
    origin = lo - (size - (hi - lo + 1)) / 2;
    for (i = q->size; i >= 1; --i) /* the old sums back to a count per rank */
        if ((j = i + (i & -i)) <= q->size) q->sum[j - 1] -= q->sum[i - 1];
    for (i = 0; i < q->size; ++i) {
        const int64_t to = q->origin + i - origin;
        if (q->sum[i] && to >= 0 && to < size) sum[to] = q->sum[i];
    }
    for (i = 1; i <= size; ++i) /* counts to sums */
        if ((j = i + (i & -i)) <= size) sum[j - 1] += sum[i - 1];
    free(q->sum);
    q->sum = sum, q->size = size, q->origin = origin;
    return 0;
}

/* No members, room around `rank`; a counter over more than 64 ranks is let go,
 * so that a fresh island's stays small. */
static void it_ranks_restart(it_ranks *q, int64_t rank) {
    if (q->size > 64) free(q->sum), q->sum = NULL, q->size = 0;
    if (q->size) memset(q->sum, 0, (size_t)q->size * sizeof(int64_t));
    q->origin = rank - q->size / 2, q->total = 0;
}

#endif
