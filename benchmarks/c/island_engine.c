/* The island engine (island_core.h) against the native kernel's loop on one
 * realization (sigma = inf unless --sigma; an elastic velocity with
 * --elastic-velocity): both from the same state (warmed by the kernel to
 * --warmup-t), timed over [warmup_t, warmup_t + t]; prints one JSON line with
 * both collision counts and CPU times and the largest differences of the
 * sorted (x mod L, v) multisets.
 *
 *   island_engine [--n 20000] [--seed 0] [--r0 0.5] [--delta 0.004] [--sigma inf]
 *                 [--elastic-velocity 0] [--state FILE] [--warmup-t 0] [--t 100] [--switch-t 0]
 *
 * With --switch-t S the island run is the kernel's loop for [0, S] and the
 * island engine for the rest of the interval; with S < 0 the engine's own
 * switch (ig_evolve_switching), and the line's switch_t is the time (from
 * warmup_t) at which it took over (S where it did not).
 *
 * Build: cc -O2 -o island_engine island_engine.c -lm
 */
#include <string.h>
#include <time.h>

#include "../../granjax/granular/native/island_core.h"
#include "ring_state.h"

typedef struct {
    double x, v;
} point;

static int by_point(const void *a, const void *b) {
    const point *p = (const point *)a, *q = (const point *)b;
    if (p->x != q->x) return (p->x > q->x) - (p->x < q->x);
    return (p->v > q->v) - (p->v < q->v);
}

static double cpu_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv) {
    int64_t n = 20000, i;
    double warmup = 0, t = 100, switch_t = 0, length, dx = 0, dv = 0, c0, c1, c2;
    uint64_t seed = 0;
    const char *state = NULL;
    gj_law law = {0.5, 0.004, INFINITY, 1, 0.0, 0.0, 0.0};
    gj_guard guard = {0, 1, INFINITY, INFINITY, 0.0, 1};
    double *x, *v, *x2, *v2;
    point *p, *q;
    gj_result ordered;
    int64_t islands;
    double island_size;
    char sigma_text[32];
    int a;
    for (a = 1; a + 1 < argc; a += 2) {
        const char *key = argv[a], *value = argv[a + 1];
        if (!strcmp(key, "--n")) n = atoll(value);
        else if (!strcmp(key, "--seed")) seed = strtoull(value, NULL, 10);
        else if (!strcmp(key, "--r0")) law.r0 = atof(value);
        else if (!strcmp(key, "--delta")) law.delta = atof(value);
        else if (!strcmp(key, "--sigma")) law.sigma = atof(value), law.step = isinf(law.sigma);
        else if (!strcmp(key, "--elastic-velocity")) law.elastic_velocity = atof(value);
        else if (!strcmp(key, "--state")) state = value;
        else if (!strcmp(key, "--warmup-t")) warmup = atof(value);
        else if (!strcmp(key, "--t")) t = atof(value);
        else if (!strcmp(key, "--switch-t")) switch_t = atof(value);
        else {
            fprintf(stderr, "island_engine: unknown option %s\n", key);
            return 2;
        }
    }
    length = (double)n;
    x = (double *)malloc((size_t)n * sizeof(double)), v = (double *)malloc((size_t)n * sizeof(double));
    x2 = (double *)malloc((size_t)n * sizeof(double)), v2 = (double *)malloc((size_t)n * sizeof(double));
    if (!state) paper_state(n, length, seed, x, v);
    else if (read_state(state, n, x, v)) return 2;
    if (warmup > 0) gj_evolve(2, n, length, x, v, NULL, warmup, &law, &guard);
    island_size = ig_mean_island_size(n, v, ig_elastic_below(&law));
    memcpy(x2, x, (size_t)n * sizeof(double));
    memcpy(v2, v, (size_t)n * sizeof(double));
    c0 = cpu_now();
    ordered = gj_evolve(2, n, length, x, v, NULL, t, &law, &guard);
    c1 = cpu_now();
    if (switch_t < 0) {
        double islands_from;
        islands = ig_evolve_switching(n, length, x2, v2, t, &law, &guard, &islands_from).collisions;
        if (isfinite(islands_from)) switch_t = islands_from;
    }
    else {
        islands = switch_t > 0 ? gj_evolve(2, n, length, x2, v2, NULL, switch_t, &law, &guard).collisions : 0;
        islands += ig_evolve(n, length, x2, v2, t - switch_t, &law).collisions;
    }
    c2 = cpu_now();
    if (law.step) strcpy(sigma_text, "\"inf\"");
    else snprintf(sigma_text, sizeof sigma_text, "%.17g", law.sigma);
    p = (point *)malloc((size_t)n * sizeof(point)), q = (point *)malloc((size_t)n * sizeof(point));
    for (i = 0; i < n; ++i) {
        p[i].x = fmod(fmod(x[i], length) + length, length), p[i].v = v[i];
        q[i].x = fmod(fmod(x2[i], length) + length, length), q[i].v = v2[i];
    }
    qsort(p, (size_t)n, sizeof(point), by_point);
    qsort(q, (size_t)n, sizeof(point), by_point);
    for (i = 0; i < n; ++i) {
        double e = fabs(p[i].x - q[i].x);
        if (e > length / 2) e = length - e;
        if (e > dx) dx = e;
        if (fabs(p[i].v - q[i].v) > dv) dv = fabs(p[i].v - q[i].v);
    }
    printf("{\"program\": \"island_engine\", \"n\": %lld, \"warmup_t\": %.17g, \"t\": %.17g, \"delta\": %.17g, "
           "\"sigma\": %s, \"elastic_velocity\": %.17g, "
           "\"switch_t\": %.17g, \"island_size\": %.2f, \"ordered_collisions\": %lld, \"island_collisions\": %lld, \"ordered_cpu_seconds\": %.4f, "
           "\"island_cpu_seconds\": %.4f, \"speedup\": %.3f, \"max_dx\": %.3g, \"max_dv\": %.3g}\n",
           (long long)n, warmup, t, law.delta, sigma_text, law.elastic_velocity, switch_t, island_size, (long long)ordered.collisions, (long long)islands, c1 - c0, c2 - c1,
           (c1 - c0) / (c2 - c1), dx, dv);
    return 0;
}
