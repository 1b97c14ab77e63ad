/* Exact sequential event-driven granular gas on a ring (one realization).
 *
 * N unit masses on a ring of length L, unwrapped non-decreasing positions; pair k
 * is (k, k+1), pair N-1 is (N-1, 0) across the wrap (gap x_0 + L - x_{N-1}).
 * A collision of i (left) and j (right) at relative velocity v_rel = v_i - v_j:
 *   v_i' = v_i (1-r)/2 + v_j (1+r)/2,  v_j' = v_j (1-r)/2 + v_i (1+r)/2,
 *   r = (1 - r0) exp(-|v_rel/delta|^sigma) + r0   (sigma = inf: step at delta).
 * Lazy free streaming: each particle keeps (x, v, time of last update). Each pair
 * holds its next collision time in a d-ary min-heap of (time, pair) nodes; ties
 * go to the lower pair index, so the event order does not depend on the heap.
 * Prediction streams both particles to the later of their update times; an
 * approaching pair at gap <= 0 (contact, to rounding) collides at once. A
 * collision streams both to the event time and places both at their midpoint.
 * Events with time > t_end are not processed; every particle ends at t_end.
 *
 * Plain C99 that also compiles as C++: used by benchmarks/c/granular_heap.c and
 * by the XLA FFI kernel granular_ffi.cc.
 */
#ifndef GRANJAX_GRANULAR_CORE_H
#define GRANJAX_GRANULAR_CORE_H

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#if defined(__GNUC__) || defined(__clang__)
#define GJ_INLINE static inline __attribute__((always_inline))
#else
#define GJ_INLINE static inline
#endif

enum { GJ_OK = 0, GJ_COLLAPSE = 1, GJ_COLLISION_CAP = 2, GJ_NO_MEMORY = 3 };

typedef struct {
    double r0, delta, sigma;
    int step;                  /* sigma = inf */
    double elastic_tolerance;  /* r := 1 when 1 - r < tol; 0: exact */
    double saturation;         /* |v_rel| above which r rounds to r0 (set by gj_evolve) */
} gj_restitution;

/* Collapse guard: stop when, over a window of `window` collisions, the contact
 * predictions (gap <= 0) exceed `contact_ratio` per collision; or when one call
 * exceeds `max_collisions` (<= 0: no cap). window <= 0 disables the ratio test. */
typedef struct {
    int64_t window;
    double contact_ratio;
    int64_t max_collisions;
} gj_guard;

typedef struct {
    int64_t collisions;
    int64_t contacts;  /* predictions that found an approaching pair at gap <= 0 */
    int status;        /* GJ_OK or the reason the run stopped early */
    double time;       /* t_end, or the time of the last event when stopped */
} gj_result;

typedef struct {
    double x, v, t;
} gj_particle;

typedef struct {
    double key;
    int64_t id;
} gj_node;

GJ_INLINE double gj_coefficient(const gj_restitution *rest, double v_rel) {
    double u = fabs(v_rel), r;
    if (rest->step)
        r = u < rest->delta ? 1.0 : rest->r0;
    else if (u > rest->saturation)
        r = rest->r0;
    else if (rest->delta > 0)
        r = (1.0 - rest->r0) * exp(-pow(u / rest->delta, rest->sigma)) + rest->r0;
    else
        r = rest->r0;
    return 1.0 - r < rest->elastic_tolerance ? 1.0 : r;
}

/* Beyond this |v_rel|, (1 - r0) exp(-|v_rel/delta|^sigma) < ulp(r0) / 8, so the
 * formula rounds to r0 exactly and exp and pow can be skipped (the margins cover
 * their rounding). */
GJ_INLINE double gj_saturation(const gj_restitution *rest) {
    double y;
    if (rest->step || !(rest->delta > 0) || !(rest->r0 > 0) || !(rest->r0 < 1)) return INFINITY;
    y = log(8.0 * (1.0 - rest->r0) / (nextafter(rest->r0, 2.0) - rest->r0)) + 1.0;
    return rest->delta * pow(y, 1.0 / rest->sigma) * (1.0 + 1e-9);
}

GJ_INLINE int gj_less(gj_node a, gj_node b) {
    return a.key < b.key || (a.key == b.key && a.id < b.id);
}

GJ_INLINE void gj_sift_up(gj_node *heap, int64_t *where, int64_t i, int arity) {
    gj_node node = heap[i];
    while (i > 0) {
        int64_t parent = (i - 1) / arity;
        if (!gj_less(node, heap[parent])) break;
        heap[i] = heap[parent];
        where[heap[i].id] = i;
        i = parent;
    }
    heap[i] = node;
    where[node.id] = i;
}

GJ_INLINE void gj_sift_down(gj_node *heap, int64_t *where, int64_t n, int64_t i, int arity) {
    gj_node node = heap[i];
    for (;;) {
        int64_t first = arity * i + 1, end = first + arity, best = first, c;
        if (first >= n) break;
        if (end > n) end = n;
        for (c = first + 1; c < end; ++c)
            if (gj_less(heap[c], heap[best])) best = c;
        if (!gj_less(heap[best], node)) break;
        heap[i] = heap[best];
        where[heap[i].id] = i;
        i = best;
    }
    heap[i] = node;
    where[node.id] = i;
}

/* Set the key of pair id; pairs with no collision ahead (key inf) leave the heap. */
GJ_INLINE void gj_update(gj_node *heap, int64_t *where, int64_t *size, int64_t id, double key, int arity) {
    int64_t i = where[id];
    if (i < 0) {
        if (key == INFINITY) return;
        i = (*size)++;
        heap[i].key = key;
        heap[i].id = id;
        gj_sift_up(heap, where, i, arity);
        return;
    }
    if (key == INFINITY) {
        gj_node last = heap[--*size];
        where[id] = -1;
        if (i == *size) return;
        key = last.key;
        id = last.id;
        heap[i] = last;
        where[id] = i;
        gj_sift_up(heap, where, i, arity);
        gj_sift_down(heap, where, *size, where[id], arity);
        return;
    }
    {
        double old = heap[i].key;
        heap[i].key = key;
        if (key < old)
            gj_sift_up(heap, where, i, arity);
        else if (key > old)
            gj_sift_down(heap, where, *size, i, arity);
    }
}

/* Next collision time of pair k (k, k+1 mod n); counts contact predictions. */
GJ_INLINE double gj_predict(const gj_particle *p, int64_t n, double length, int64_t k, int64_t *contacts) {
    int64_t j = k + 1 == n ? 0 : k + 1;
    gj_particle a = p[k], b = p[j];
    double dv = a.v - b.v, later, gap;
    if (!(dv > 0)) return INFINITY;
    later = a.t > b.t ? a.t : b.t;
    gap = (b.x + b.v * (later - b.t) + (j == 0 ? length : 0.0)) - (a.x + a.v * (later - a.t));
    if (gap <= 0) {
        ++*contacts;
        return later;
    }
    return later + gap / dv;
}

/* Evolve one realization, x and v (n values each, all at time t0) in place, to
 * t_end. arity: heap arity (2 or 4 are the tested ones). */
GJ_INLINE gj_result gj_evolve(int arity, int64_t n, double length, double *x, double *v, double t0,
                              double t_end, const gj_restitution *model, const gj_guard *guard) {
    gj_restitution full = *model, *rest = &full;
    gj_result result = {0, 0, GJ_OK, t_end};
    gj_particle *p = (gj_particle *)malloc((size_t)n * sizeof(gj_particle));
    /* 64-byte nodes groups: the children 4i+1..4i+4 of node i share one cache line. */
    gj_node *block = (gj_node *)aligned_alloc(64, (((size_t)n + 3) * sizeof(gj_node) + 63) / 64 * 64);
    gj_node *heap = block ? block + 3 : NULL;
    int64_t *where = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    int64_t i, k, size = 0, window_contacts = 0, window_end = guard->window;
    full.saturation = gj_saturation(model);
    if (!p || !heap || !where) {
        free(p), free(block), free(where);
        result.status = GJ_NO_MEMORY;
        result.time = t0;
        return result;
    }
    for (i = 0; i < n; ++i) {
        p[i].x = x[i];
        p[i].v = v[i];
        p[i].t = t0;
    }
    for (k = 0; k < n; ++k) {
        double key = gj_predict(p, n, length, k, &result.contacts);
        where[k] = -1;
        if (key < INFINITY) {
            heap[size].key = key;
            heap[size].id = k;
            where[k] = size++;
        }
    }
    for (k = (size - 2) / arity; k >= 0; --k) gj_sift_down(heap, where, size, k, arity);

    while (size > 0 && heap[0].key <= t_end) {
        double tc = heap[0].key, shift, xi, xj, mid, vi, vj, r, keep, pass;
        int64_t j, before = result.contacts;
        k = heap[0].id;
        j = k + 1 == n ? 0 : k + 1;
        shift = j == 0 ? length : 0.0;
        xi = p[k].x + p[k].v * (tc - p[k].t);
        xj = p[j].x + p[j].v * (tc - p[j].t) + shift;
        mid = 0.5 * (xi + xj);
        vi = p[k].v;
        vj = p[j].v;
        r = gj_coefficient(rest, vi - vj);
        keep = 0.5 * (1.0 - r);
        pass = 0.5 * (1.0 + r);
        p[k].v = vi * keep + vj * pass;
        p[j].v = vj * keep + vi * pass;
        p[k].x = mid;
        p[j].x = mid - shift;
        p[k].t = tc;
        p[j].t = tc;
        ++result.collisions;
        result.time = tc;
        gj_update(heap, where, &size, k, gj_predict(p, n, length, k, &result.contacts), arity);
        i = k == 0 ? n - 1 : k - 1;
        gj_update(heap, where, &size, i, gj_predict(p, n, length, i, &result.contacts), arity);
        gj_update(heap, where, &size, j, gj_predict(p, n, length, j, &result.contacts), arity);
        window_contacts += result.contacts - before;
        if (guard->window > 0 && result.collisions == window_end) {
            if ((double)window_contacts > guard->contact_ratio * (double)guard->window) {
                result.status = GJ_COLLAPSE;
                break;
            }
            window_contacts = 0;
            window_end += guard->window;
        }
        if (guard->max_collisions > 0 && result.collisions >= guard->max_collisions) {
            result.status = GJ_COLLISION_CAP;
            break;
        }
    }
    if (result.status == GJ_OK) result.time = t_end;
    for (i = 0; i < n; ++i) {
        x[i] = p[i].x + p[i].v * (result.time - p[i].t);
        v[i] = p[i].v;
    }
    free(p), free(block), free(where);
    return result;
}

#endif
