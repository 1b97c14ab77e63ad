/* Sequential C baseline: one realization of the exact event-driven granular gas
 * on a ring, the plain event loop (`baseline_evolve` below: particle rows
 * (f, v, t) and a separate offset array; per event the collided pair leaves the
 * heap and both neighbour pairs are updated, three heap operations; r(v_rel)
 * with pow and exp), with a binary or a 4-ary heap of (time, pair) nodes (the
 * heap of granjax/granular/native/granular_core.h). `--code kernel` times the
 * native engine's own loop (`gj_evolve`) instead, on the same state, for
 * single-core comparisons without Python.
 *
 * Initial condition as in the paper from an own generator, or with --state FILE
 * one realization of granjax's (ring_state.h).
 *
 *   granular_heap [--n 20000] [--length L=N] [--seed 0] [--t 100] [--r0 0.5]
 *                 [--delta 0.001] [--sigma 3|inf] [--elastic-velocity 0] [--arity 2|4]
 *                 [--warmup-t 0] [--code baseline|kernel] [--state FILE]
 *
 * Evolves to warmup_t untimed (a clustered state), then times [warmup_t,
 * warmup_t + t]. Prints one JSON line: collisions (in the timed interval),
 * wall and CPU seconds, and collisions per second of each (CPU time is the
 * fairer measure on a machine shared with other work).
 * Build: cc -O2 -o granular_heap granular_heap.c -lm
 */
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "../../granjax/granular/native/granular_core.h"
#include "ring_state.h"

typedef struct {
    double f, v, t;
} baseline_particle;

static double baseline_predict(baseline_particle a, baseline_particle b, double offset, int64_t *contacts) {
    double t0 = a.t > b.t ? a.t : b.t;
    double gap = offset + ((b.f + b.v * (t0 - b.t)) - (a.f + a.v * (t0 - a.t)));
    if (gap <= 0) ++*contacts;
    if (!(a.v - b.v > 0)) return INFINITY;
    return gap <= 0 ? t0 : t0 + gap / (a.v - b.v);
}

/* The exact model without guard or memory, by `stop` (an elastic velocity: r = 1
 * below it); the final positions as gj_evolve's (order clamp included). */
static gj_result baseline_evolve(int arity, int64_t n, double length, double *x, double *v, double stop,
                                 const gj_law *law) {
    gj_result result = {0, 0, GJ_OK, stop, 0.0};
    const double saturation = gj_saturation(law);
    baseline_particle *p = (baseline_particle *)malloc((size_t)n * sizeof(baseline_particle));
    double *origin = (double *)malloc((size_t)n * sizeof(double));
    double *offset = (double *)malloc((size_t)n * sizeof(double));
    int64_t *where = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    gj_node *block = (gj_node *)aligned_alloc(64, (((size_t)n + 3) * sizeof(gj_node) + 63) / 64 * 64);
    gj_heap heap = {block + 3, where, 0, arity};
    int64_t i, k;
    for (i = 0; i < n; ++i) {
        origin[i] = floor(x[i]);
        p[i].f = x[i] - origin[i];
        p[i].v = v[i];
        p[i].t = 0.0;
    }
    for (k = 0; k + 1 < n; ++k) offset[k] = origin[k + 1] - origin[k];
    offset[n - 1] = (origin[0] - origin[n - 1]) + length;
    for (k = 0; k < n; ++k)
        gj_append(&heap, k, baseline_predict(p[k], p[k + 1 == n ? 0 : k + 1], offset[k], &result.contacts));
    gj_heapify(&heap);
    while (heap.size > 0 && heap.node[0].key <= stop) {
        const double when = heap.node[0].key;
        int64_t j, left;
        double at_i, at_j, half_gap, vi, vj, u, r;
        k = heap.node[0].id;
        j = k + 1 == n ? 0 : k + 1;
        left = k == 0 ? n - 1 : k - 1;
        at_i = p[k].f + p[k].v * (when - p[k].t);
        at_j = p[j].f + p[j].v * (when - p[j].t);
        half_gap = (offset[k] + (at_j - at_i)) / 2;
        vi = p[k].v;
        vj = p[j].v;
        u = fabs(vi - vj);
        if (u < law->elastic_velocity)
            r = 1.0;
        else if (law->step)
            r = u < law->delta ? 1.0 : law->r0;
        else if (u > saturation || !(law->delta > 0))
            r = law->r0;
        else
            r = (1.0 - law->r0) * exp(-pow(u / law->delta, law->sigma)) + law->r0;
        p[k].f = at_i + half_gap;
        p[k].v = vi * (1.0 - r) / 2 + vj * (1.0 + r) / 2;
        p[k].t = when;
        p[j].f = at_j - half_gap;
        p[j].v = vj * (1.0 - r) / 2 + vi * (1.0 + r) / 2;
        p[j].t = when;
        ++result.collisions;
        gj_update(&heap, k, INFINITY);
        gj_update(&heap, left, baseline_predict(p[left], p[k], offset[left], &result.contacts));
        gj_update(&heap, j, baseline_predict(p[j], p[j + 1 == n ? 0 : j + 1], offset[j], &result.contacts));
    }
    for (i = 0; i < n; ++i) {
        x[i] = origin[i] + (p[i].f + p[i].v * (stop - p[i].t));
        v[i] = p[i].v;
    }
    result.order_correction = gj_order_clamp(n, length, x);
    free(p), free(origin), free(offset), free(where), free(block);
    return result;
}

static double now(clockid_t clock) {
    struct timespec ts;
    clock_gettime(clock, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv) {
    int64_t n = 20000;
    double length = -1, t = 100, warmup = 0, start, cpu_start, wall, cpu;
    uint64_t seed = 0;
    int arity = 4, a, kernel = 0;
    gj_law law = {0.5, 0.001, 3.0, 0, 0.0, 0.0, 0.0};
    gj_guard guard = {0, 1, INFINITY, INFINITY, 0.0, 1};
    gj_result result;
    double *x, *v;
    const char *state = NULL;

    for (a = 1; a + 1 < argc; a += 2) {
        const char *key = argv[a], *value = argv[a + 1];
        if (!strcmp(key, "--n")) n = atoll(value);
        else if (!strcmp(key, "--length")) length = atof(value);
        else if (!strcmp(key, "--seed")) seed = strtoull(value, NULL, 10);
        else if (!strcmp(key, "--t")) t = atof(value);
        else if (!strcmp(key, "--r0")) law.r0 = atof(value);
        else if (!strcmp(key, "--delta")) law.delta = atof(value);
        else if (!strcmp(key, "--sigma")) law.sigma = strtod(value, NULL);
        else if (!strcmp(key, "--elastic-velocity")) law.elastic_velocity = atof(value);
        else if (!strcmp(key, "--arity")) arity = atoi(value);
        else if (!strcmp(key, "--warmup-t")) warmup = atof(value);
        else if (!strcmp(key, "--state")) state = value;
        else if (!strcmp(key, "--code") && (!strcmp(value, "baseline") || !strcmp(value, "kernel")))
            kernel = !strcmp(value, "kernel");
        else {
            fprintf(stderr, "granular_heap: unknown option %s\n", key);
            return 2;
        }
    }
    if (a != argc || n < 2 || (arity != 2 && arity != 4) || !(t >= 0) || !(warmup >= 0) || !(law.sigma > 0)) {
        fprintf(stderr, "granular_heap: bad arguments (see the header of granular_heap.c)\n");
        return 2;
    }
    if (length <= 0) length = (double)n;
    law.step = isinf(law.sigma);

    x = (double *)malloc((size_t)n * sizeof(double));
    v = (double *)malloc((size_t)n * sizeof(double));
    if (!state)
        paper_state(n, length, seed, x, v);
    else if (read_state(state, n, x, v))
        return 2;

    if (warmup > 0)
        result = kernel ? gj_evolve(arity, n, length, x, v, NULL, warmup, &law, &guard)
                        : baseline_evolve(arity, n, length, x, v, warmup, &law);
    start = now(CLOCK_MONOTONIC);
    cpu_start = now(CLOCK_PROCESS_CPUTIME_ID);
    result = kernel ? gj_evolve(arity, n, length, x, v, NULL, t, &law, &guard)
                    : baseline_evolve(arity, n, length, x, v, t, &law);
    wall = now(CLOCK_MONOTONIC) - start;
    cpu = now(CLOCK_PROCESS_CPUTIME_ID) - cpu_start;
    printf("{\"program\": \"granular_heap\", \"code\": \"%s\", \"heap_arity\": %d, \"n\": %lld, \"length\": %.17g, "
           "\"seed\": %llu, \"sample\": \"%s\", \"warmup_t\": %.17g, \"t\": %.17g, \"r0\": %.17g, \"delta\": %.17g, \"sigma\": %s%.17g%s, "
           "\"elastic_velocity\": %.17g, \"collisions\": %lld, \"contacts\": %lld, \"status\": %d, \"wall_seconds\": %.6f, "
           "\"cpu_seconds\": %.6f, \"collisions_per_second\": %.6g, \"collisions_per_cpu_second\": %.6g}\n",
           kernel ? "kernel" : "baseline", arity, (long long)n, length, (unsigned long long)seed, state ? "file" : "own", warmup, t, law.r0,
           law.delta, law.step ? "\"" : "", law.step ? INFINITY : law.sigma, law.step ? "\"" : "",
           law.elastic_velocity, (long long)result.collisions, (long long)result.contacts, result.status, wall, cpu,
           result.collisions / wall, result.collisions / cpu);
    free(x), free(v);
    return result.status == GJ_OK ? 0 : 1;
}
