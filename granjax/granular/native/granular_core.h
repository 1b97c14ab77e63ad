/* Exact sequential event-driven granular gas on a ring (one realization).
 *
 * N unit masses on a ring of length L, unwrapped non-decreasing positions; pair k
 * is (k, k+1), pair N-1 is (N-1, 0) across the wrap (gap x_0 + L - x_{N-1}).
 * A collision of i (left) and j (right) at relative velocity v_rel = v_i - v_j:
 *   v_i' = v_i (1-r)/2 + v_j (1+r)/2,  v_j' = v_j (1-r)/2 + v_i (1+r)/2,
 *   r = (1 - r0) exp(-|v_rel/delta|^sigma) + r0   (sigma = inf: step at delta).
 *
 * The arithmetic is that of the JAX engine (granjax/granular/_jax.py), operation
 * for operation:
 * - each particle is one 32-byte row (f, v, t, offset): position relative to its
 *   origin floor(x) at the start of the call (so gaps are rounded at O(1), not
 *   O(L)), velocity, time of its last update relative to the start of the call
 *   (lazy streaming), and the origin of its right neighbour minus its own (+ L
 *   across the wrap: pair k's offset);
 * - each pair's next collision time sits in a d-ary min-heap of (time, pair)
 *   nodes; pairs that never meet (time inf) are left out; ties go to the lower
 *   pair index, so the event order does not depend on the heap or on how it is
 *   updated: the collided pair leaves the root, and a neighbour pair that was
 *   not in the heap takes the root slot over (one sift instead of two);
 * - r(v_rel) evaluates |v_rel/delta|^sigma by repeated squaring for integer
 *   sigma <= 64, by square roots for sigma = 1/2 and 1/4, e^(sigma ln s)
 *   otherwise: the rule of granjax.restitution.power_steps, shared with the JAX
 *   engine and the reference; exp and ln are the kernel's own (gj_exp, gj_log:
 *   the JAX engine's portable arithmetic, so no libm decides a bit);
 * - a prediction streams both particles to the later of their update times; a
 *   closing pair at gap <= 0 (contact, to rounding) collides at once; every
 *   prediction with gap <= 0 is counted as a contact (the collapse signal);
 * - a collision streams both to the event time and puts both at their midpoint;
 *   the collided pair itself is receding (or comoving for r = 0): time inf;
 * - events later than `stop` are not processed; every particle ends at `stop`,
 *   and rounding is kept from breaking the order (running max, then the wrap);
 *   the largest distance this final clamp moves a particle is reported
 *   (order_correction): rounding-sized in a correct run, O(v t) after a missed
 *   collision.
 *
 * Plain C99 that also compiles as C++: used by benchmarks/c/granular_heap.c and
 * by the XLA FFI kernel granular_ffi.cc.
 */
#ifndef GRANJAX_GRANULAR_CORE_H
#define GRANJAX_GRANULAR_CORE_H

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#if defined(__GNUC__) || defined(__clang__)
#define GJ_INLINE static inline __attribute__((always_inline))
#else
#define GJ_INLINE static inline
#endif

/* Status codes, as granjax.granular.Status (a test checks that they agree). */
enum { GJ_OK = 0, GJ_CONTACT_COLLAPSE = 1, GJ_RATE_COLLAPSE = 2, GJ_NO_MEMORY = 3, GJ_FAULT = 4 };

/* The collision law (granjax.restitution.CollisionLaw): r(v_rel) and its
 * departures from the exact model; an absent departure is 0, which no
 * collision meets. */
typedef struct {
    double r0, delta, sigma;
    int step;                  /* sigma = inf */
    double elastic_tolerance;  /* r := 1 when 1 - r < tol */
    double elastic_velocity;   /* r := 1 when |v_rel| < it */
    double tc_time;            /* TC model: r := 1 when a particle collided less than tc_time ago */
} gj_law;

/* Collapse guard (granjax.granular.CollapseGuard): at the end of every window of
 * `window` collisions, flag it if it ran faster than `max_collision_rate`
 * collisions per particle per unit time (rate) or had more than
 * `max_contact_share` contacts per collision and ran faster than
 * `contact_rate_floor` (contact). Stop at the `patience`-th consecutive flagged
 * window (GJ_CONTACT_COLLAPSE if it had the contact flag, else
 * GJ_RATE_COLLAPSE), or with GJ_RATE_COLLAPSE at the `stall_patience`-th
 * consecutive window during which the clock did not move (0 counts as 1).
 * window <= 0 switches the guard off; inf switches one signal off, INT64_MAX
 * the stall rule. */
typedef struct {
    int64_t window;
    int64_t patience;
    double max_contact_share;
    double max_collision_rate;
    double contact_rate_floor;
    int64_t stall_patience;
} gj_guard;

/* The guard's count of the open window (collisions, contacts, start time) and of
 * the flagged (strikes) and stalled windows in a row. */
typedef struct {
    int64_t collisions, contacts, strikes, stalls;
    double start;
} gj_window;

typedef struct {
    int64_t collisions;
    int64_t contacts;         /* predictions that found gap <= 0 */
    int status;               /* GJ_OK or the reason the run stopped early */
    double reached;           /* stop, or the time of the last collision when stopped */
    double order_correction;  /* largest |x_final - x_streamed| of the final order clamp */
} gj_result;

typedef struct {
    double f, v, t, offset;
} gj_particle;

/* A no-op in the production build; benchmarks/c/island_probe.c defines it to see each collision (i, j, r, rows). */
#ifndef GJ_AFTER_COLLISION
#define GJ_AFTER_COLLISION(i, j, r, rows) ((void)0)
#endif

typedef struct {
    double key;
    int64_t id;
} gj_node;

/* Beyond this |v_rel|, (1 - r0) exp(-|v_rel/delta|^sigma) < ulp(r0) / 8, so the
 * formula rounds to r0 and exp and pow can be skipped (the margins cover their
 * rounding). */
GJ_INLINE double gj_saturation(const gj_law *law) {
    double y;
    if (law->step || !(law->delta > 0) || !(law->r0 > 0) || !(law->r0 < 1)) return INFINITY;
    y = log(8.0 * (1.0 - law->r0) / (nextafter(law->r0, 2.0) - law->r0)) + 1.0;
    return law->delta * pow(y, 1.0 / law->sigma) * (1.0 + 1e-9);
}

/* e^x in + - * / and exact powers of two, within 1 ulp (docs/physics.md): the
 * arithmetic of granjax.restitution.elementary_exp operation for operation, so that
 * r(v_rel) does not depend on the machine's libm (glibc picks its exp by CPU
 * features). x = k ln 2 + r with k = round(x / ln 2), half to even (nearbyint in the
 * default rounding mode); r by a two-part ln 2; e^r = 1 + (r + r^2 q(r)), q by
 * Horner; 2^k in two exact factors. The kernel is built with -ffp-contract=off, so
 * no multiply-add fuses. */
static const double GJ_LN2_HI = 0x1.62e42fee00000p-1, GJ_LN2_LO = 0x1.a39ef35793c76p-33;
static const double GJ_EXP_COEFFICIENTS[12] = { /* 1/13!, ..., 1/2! */
    0x1.6124613a86d09p-33, 0x1.1eed8eff8d898p-29, 0x1.ae64567f544e4p-26, 0x1.27e4fb7789f5cp-22,
    0x1.71de3a556c734p-19, 0x1.a01a01a01a01ap-16, 0x1.a01a01a01a01ap-13, 0x1.6c16c16c16c17p-10,
    0x1.1111111111111p-7,  0x1.5555555555555p-5,  0x1.5555555555555p-3,  0x1.0000000000000p-1};
static const double GJ_LOG_COEFFICIENTS[11] = { /* 2/23, 2/21, ..., 2/3 */
    0x1.642c8590b2164p-4, 0x1.8618618618618p-4, 0x1.af286bca1af28p-4, 0x1.e1e1e1e1e1e1ep-4,
    0x1.1111111111111p-3, 0x1.3b13b13b13b14p-3, 0x1.745d1745d1746p-3, 0x1.c71c71c71c71cp-3,
    0x1.2492492492492p-2, 0x1.999999999999ap-2, 0x1.5555555555555p-1};

/* 2^k for integer-valued k in [-550, 550], exactly. */
GJ_INLINE double gj_pow2(double k) {
    int64_t bits = ((int64_t)k + 1023) * ((int64_t)1 << 52);
    double value;
    if (bits < 1) bits = 1;
    if (bits > (int64_t)2046 << 52) bits = (int64_t)2046 << 52;
    memcpy(&value, &bits, sizeof value);
    return value;
}

GJ_INLINE double gj_exp(double x) {
    double k, r, tail, half;
    int i;
    if (x != x) return x;
    if (x < -0x1.749999999999ap+9) return 0.0;     /* -745.2 */
    if (x > 0x1.62e3d70a3d70ap+9) return INFINITY; /* 709.78 */
    k = fmin(fmax(nearbyint(x * 0x1.71547652b82fep+0), -1100.0), 1100.0); /* x / ln 2 */
    r = (x - k * GJ_LN2_HI) - k * GJ_LN2_LO;
    tail = GJ_EXP_COEFFICIENTS[0];
    for (i = 1; i < 12; ++i) tail = tail * r + GJ_EXP_COEFFICIENTS[i];
    half = floor(k / 2);
    return (1.0 + (r + (r * r) * tail)) * gj_pow2(half) * gj_pow2(k - half);
}

/* ln x for positive normal x within 1 ulp: granjax.restitution.elementary_log,
 * operation for operation: x = 2^k (1 + f), 1 + f in (sqrt(2)/2, sqrt(2)], and
 * ln(1 + f) = 2 atanh(s), s = f / (2 + f), written as f minus small corrections. */
GJ_INLINE double gj_log(double x) {
    int64_t bits, exponent;
    double mantissa, k, f, s, s2, tail = 0.0, half_square;
    int big, i;
    memcpy(&bits, &x, sizeof bits);
    exponent = ((bits >> 52) & 0x7FF) - 1023;
    bits = (bits & (((int64_t)1 << 52) - 1)) | ((int64_t)1023 << 52);
    memcpy(&mantissa, &bits, sizeof mantissa);
    big = mantissa > 0x1.6a09e667f3bcdp+0; /* sqrt(2) */
    if (big) mantissa = mantissa / 2;
    k = (double)(exponent + big);
    f = mantissa - 1;
    s = f / (2 + f);
    s2 = s * s;
    for (i = 0; i < 11; ++i) tail = tail * s2 + GJ_LOG_COEFFICIENTS[i];
    tail = tail * s2;
    half_square = 0.5 * f * f;
    return k * GJ_LN2_HI - ((half_square - (s * (half_square + tail) + k * GJ_LN2_LO)) - f);
}

/* How s^sigma is evaluated (granjax.restitution.power_steps): n > 0 for integer
 * sigma = n <= 64 (repeated squaring), -2 for sigma = 1/2 (sqrt), -4 for 1/4
 * (sqrt of sqrt), 0 for e^(sigma ln s) by gj_exp and gj_log. */
GJ_INLINE int gj_power_steps(double sigma) {
    if (sigma >= 1 && sigma <= 64 && sigma == floor(sigma)) return (int)sigma;
    if (sigma == 0.5) return -2;
    if (sigma == 0.25) return -4;
    return 0;
}

/* s^sigma: for n > 0, square-and-multiply over the bits of n from the top
 * (s^3 = (s s) s, s^4 = (s s)(s s), s^5 = ((s s)(s s)) s). */
GJ_INLINE double gj_power(double s, double sigma, int steps) {
    if (steps > 0) {
        double p = s;
        int bit = 1;
        while (bit * 2 <= steps) bit *= 2;
        for (bit /= 2; bit > 0; bit /= 2) {
            p *= p;
            if (steps & bit) p *= s;
        }
        return p;
    }
    if (steps == -2) return sqrt(s);
    if (steps == -4) return sqrt(sqrt(s));
    return s > 0 ? gj_exp(sigma * gj_log(s)) : 0.0;
}

GJ_INLINE double gj_coefficient(const gj_law *law, double saturation, int steps, double v_rel) {
    double u = fabs(v_rel), r;
    if (u < law->elastic_velocity)
        return 1.0;
    if (law->step)
        r = u < law->delta ? 1.0 : law->r0;
    else if (u > saturation || !(law->delta > 0))
        r = law->r0;
    else
        r = (1.0 - law->r0) * gj_exp(-gj_power(u / law->delta, law->sigma, steps)) + law->r0;
    return 1.0 - r < law->elastic_tolerance ? 1.0 : r;
}

/* A d-ary min-heap of (time, pair) nodes: node[0, size) in heap order,
 * where[id] the slot of pair id (-1: not in the heap). */
typedef struct {
    gj_node *node;
    int64_t *where;
    int64_t size;
    int arity;
} gj_heap;

GJ_INLINE int gj_less(gj_node a, gj_node b) {
    return a.key < b.key || (a.key == b.key && a.id < b.id);
}

GJ_INLINE void gj_sift_up(gj_heap *h, int64_t i) {
    gj_node *heap = h->node;
    int64_t *where = h->where;
    const int arity = h->arity;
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

GJ_INLINE void gj_sift_down(gj_heap *h, int64_t i) {
    gj_node *heap = h->node;
    int64_t *where = h->where;
    const int64_t size = h->size;
    const int arity = h->arity;
    gj_node node = heap[i];
    for (;;) {
        int64_t first = arity * i + 1, end = first + arity, best = first, c;
        if (first >= size) break;
        if (end > size) end = size;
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

/* Set the time of pair id; inf leaves the heap. */
GJ_INLINE void gj_update(gj_heap *h, int64_t id, double key) {
    int64_t i = h->where[id];
    if (i < 0) {
        if (key == INFINITY) return;
        i = h->size++;
        h->node[i].key = key;
        h->node[i].id = id;
        gj_sift_up(h, i);
    } else if (key == INFINITY) {
        gj_node last = h->node[--h->size];
        h->where[id] = -1;
        if (i == h->size) return;
        h->node[i] = last;
        h->where[last.id] = i;
        gj_sift_up(h, i);
        gj_sift_down(h, h->where[last.id]);
    } else {
        double old = h->node[i].key;
        h->node[i].key = key;
        if (key < old)
            gj_sift_up(h, i);
        else if (key > old)
            gj_sift_down(h, i);
    }
}

/* Pair id enters the unordered array of nodes with time key (pairs that never meet stay out). */
GJ_INLINE void gj_append(gj_heap *h, int64_t id, double key) {
    h->where[id] = -1;
    if (key < INFINITY) {
        h->node[h->size].key = key;
        h->node[h->size].id = id;
        h->where[id] = h->size++;
    }
}

/* Order the appended nodes into a heap. */
GJ_INLINE void gj_heapify(gj_heap *h) {
    int64_t k;
    /* size 0 (no pair closing) must not sift: (0 - 2) / arity rounds to 0 */
    for (k = h->size > 1 ? (h->size - 2) / h->arity : -1; k >= 0; --k) gj_sift_down(h, k);
}

/* The root leaves the heap. */
GJ_INLINE void gj_pop(gj_heap *h) {
    h->where[h->node[0].id] = -1;
    if (--h->size == 0) return;
    h->node[0] = h->node[h->size];
    gj_sift_down(h, 0);
}

/* The root leaves the heap and pair id (not in it) enters with time key < inf. */
GJ_INLINE void gj_replace_root(gj_heap *h, int64_t id, double key) {
    h->where[h->node[0].id] = -1;
    h->node[0].key = key;
    h->node[0].id = id;
    gj_sift_down(h, 0);
}

/* Next collision time of a and b (b to the right; a.offset = origin_b - origin_a,
 * + L across the wrap); counts gap <= 0 in *contacts. */
GJ_INLINE double gj_predict(const gj_particle *a, const gj_particle *b, int64_t *contacts) {
    double t0 = a->t > b->t ? a->t : b->t;
    double gap = a->offset + ((b->f + b->v * (t0 - b->t)) - (a->f + a->v * (t0 - a->t)));
    double closing = a->v - b->v;
    if (gap <= 0) ++*contacts;
    if (!(closing > 0)) return INFINITY;
    return gap <= 0 ? t0 : t0 + gap / closing;
}

/* The guard after one collision at `clock` that made `contacts` contact
 * predictions, n particles: GJ_OK to go on, else the status the run stops with. */
GJ_INLINE int gj_guard_collision(const gj_guard *guard, gj_window *w, int64_t n, double clock, int64_t contacts) {
    double elapsed;
    int contact, fast;
    w->contacts += contacts;
    if (!(guard->window > 0 && ++w->collisions >= guard->window)) return GJ_OK;
    elapsed = (double)n * (clock - w->start);
    contact = (double)w->contacts > guard->max_contact_share * (double)w->collisions &&
              (double)w->collisions > guard->contact_rate_floor * elapsed;
    fast = (double)w->collisions > guard->max_collision_rate * elapsed;
    w->strikes = contact || fast ? w->strikes + 1 : 0;
    w->stalls = elapsed == 0.0 ? w->stalls + 1 : 0;
    if (w->stalls > 0 && w->stalls >= guard->stall_patience) return GJ_RATE_COLLAPSE;
    if ((contact || fast) && w->strikes >= guard->patience) return contact ? GJ_CONTACT_COLLAPSE : GJ_RATE_COLLAPSE;
    w->collisions = w->contacts = 0;
    w->start = clock;
    return GJ_OK;
}

/* The end-of-call order clamp: x holds the n particles streamed to the end, in
 * ring order; rounding is kept from breaking the order (running max, then
 * x <= x_0 + L). Returns the largest distance it moves a particle. */
GJ_INLINE double gj_order_clamp(int64_t n, double length, double *x) {
    const double end = x[0] + length;
    double run = x[0], correction = 0.0;
    int64_t i;
    for (i = 1; i < n; ++i) {
        const double at = x[i];
        run = at < run ? run : at;
        if (run - at > correction) correction = run - at;
        x[i] = run;
        if (run > end) {
            x[i] = end;
            if (fabs(end - at) > correction) correction = fabs(end - at);
        }
    }
    return correction;
}

/* Bytes of work space gj_evolve allocates for n particles (0: more than size_t holds). */
GJ_INLINE size_t gj_work_bytes(int64_t n) {
    const size_t per_particle = sizeof(gj_particle) + 2 * sizeof(double) + sizeof(gj_node);
    if (n < 0 || (uint64_t)n > (SIZE_MAX - 128) / per_particle) return 0;
    return (size_t)n * per_particle + 128;
}

/* Evolve one realization, x and v (n values each, all at one time) in place, by
 * the time interval `stop`. arity: heap arity (2 and 4 are the tested ones).
 * last: NULL, or (the TC model) each particle's last collision time relative to
 * the start (-inf: none), updated in place. Work space that cannot be allocated
 * (or whose size overflows) ends the call with GJ_NO_MEMORY before x and v are read. */
GJ_INLINE gj_result gj_evolve(int arity, int64_t n, double length, double *x, double *v, double *last,
                              double stop, const gj_law *law, const gj_guard *guard) {
    gj_result result = {0, 0, GJ_OK, stop, 0.0};
    const double saturation = gj_saturation(law);
    const int steps = gj_power_steps(law->sigma);
    const int fits = gj_work_bytes(n) > 0;
    /* rows of 32 bytes, two to a cache line */
    gj_particle *p = fits ? (gj_particle *)aligned_alloc(64, ((size_t)n * sizeof(gj_particle) + 63) / 64 * 64) : NULL;
    double *origin = fits ? (double *)malloc((size_t)n * sizeof(double)) : NULL;
    int64_t *where = fits ? (int64_t *)malloc((size_t)n * sizeof(int64_t)) : NULL;
    /* Node groups of 64 bytes: the children 4i+1..4i+4 of node i share a cache line. */
    gj_node *block =
        fits ? (gj_node *)aligned_alloc(64, (((size_t)n + 3) * sizeof(gj_node) + 63) / 64 * 64) : NULL;
    gj_heap heap = {block ? block + 3 : NULL, where, 0, arity};
    gj_window window = {0, 0, 0, 0, 0.0};
    int64_t i, k;
    double clock = 0.0;
    if (!p || !origin || !where || !block) {
        free(p), free(origin), free(where), free(block);
        result.status = GJ_NO_MEMORY;
        result.reached = 0.0;
        return result;
    }
    for (i = 0; i < n; ++i) {
        origin[i] = floor(x[i]);
        p[i].f = x[i] - origin[i];
        p[i].v = v[i];
        p[i].t = 0.0;
    }
    for (k = 0; k + 1 < n; ++k) p[k].offset = origin[k + 1] - origin[k];
    p[n - 1].offset = (origin[0] - origin[n - 1]) + length;
    for (k = 0; k < n; ++k)
        gj_append(&heap, k, gj_predict(&p[k], &p[k + 1 == n ? 0 : k + 1], &result.contacts));
    gj_heapify(&heap);

    while (heap.size > 0 && heap.node[0].key <= stop) {
        const double when = heap.node[0].key;
        const int64_t before = result.contacts;
        int64_t j, left;
        double at_i, at_j, half_gap, vi, vj, r, keep, give, t_left, t_right;
        gj_particle *a, *b;
        k = heap.node[0].id;
        j = k + 1 == n ? 0 : k + 1;
        left = k == 0 ? n - 1 : k - 1;
        a = &p[k];
        b = &p[j];
        at_i = a->f + a->v * (when - a->t);
        at_j = b->f + b->v * (when - b->t);
        half_gap = (a->offset + (at_j - at_i)) / 2;
        vi = a->v;
        vj = b->v;
        if (last && (when - last[k] < law->tc_time || when - last[j] < law->tc_time))
            r = 1.0;
        else
            r = gj_coefficient(law, saturation, steps, vi - vj);
        if (last) last[k] = last[j] = when;
        keep = (1.0 - r) / 2;
        give = (1.0 + r) / 2;
        a->f = at_i + half_gap;
        a->v = vi * keep + vj * give;
        a->t = when;
        b->f = at_j - half_gap;
        b->v = vj * keep + vi * give;
        b->t = when;
        ++result.collisions;
        clock = when;
        GJ_AFTER_COLLISION(k, j, r, p);
        /* pair k is receding (or comoving): it leaves; a neighbour pair not in
         * the heap reuses its slot */
        t_left = gj_predict(&p[left], a, &result.contacts);
        t_right = gj_predict(b, &p[j + 1 == n ? 0 : j + 1], &result.contacts);
        if (where[left] < 0 && t_left < INFINITY) {
            gj_replace_root(&heap, left, t_left);
            gj_update(&heap, j, t_right);
        } else if (where[j] < 0 && t_right < INFINITY) {
            gj_replace_root(&heap, j, t_right);
            gj_update(&heap, left, t_left);
        } else {
            gj_pop(&heap);
            gj_update(&heap, left, t_left);
            gj_update(&heap, j, t_right);
        }
        result.status = gj_guard_collision(guard, &window, n, clock, result.contacts - before);
        if (result.status != GJ_OK) break;
    }
    if (result.status != GJ_OK) result.reached = clock;
    for (i = 0; i < n; ++i) {
        x[i] = origin[i] + (p[i].f + p[i].v * (result.reached - p[i].t));
        v[i] = p[i].v;
    }
    result.order_correction = gj_order_clamp(n, length, x);
    free(p), free(origin), free(where), free(block);
    return result;
}

#endif
