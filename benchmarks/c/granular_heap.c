/* Sequential C baseline: one realization of the exact event-driven granular gas
 * on a ring (the algorithm of granjax/granular/native/granular_core.h, shared with the
 * native engine), with a binary or a 4-ary heap of (time, pair) nodes.
 *
 * Initial condition as in the paper: N positions uniform on [0, L), sorted;
 * velocities standard normal minus their mean (own generator: splitmix64 and
 * Box-Muller, so the sample differs from granjax's, the statistics do not).
 *
 *   granular_heap [--n 20000] [--length L=N] [--seed 0] [--t 100] [--r0 0.5]
 *                 [--delta 0.001] [--sigma 3|inf] [--arity 2|4] [--warmup-t 0]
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

static uint64_t splitmix64(uint64_t *s) {
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

static double uniform(uint64_t *s) { return (double)(splitmix64(s) >> 11) * 0x1.0p-53; }

static int by_value(const void *a, const void *b) {
    double u = *(const double *)a, w = *(const double *)b;
    return (u > w) - (u < w);
}

static double now(clockid_t clock) {
    struct timespec ts;
    clock_gettime(clock, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv) {
    int64_t n = 20000, i;
    double length = -1, t = 100, warmup = 0, mean = 0, start, cpu_start, wall, cpu;
    uint64_t seed = 0, stream;
    int arity = 4, a;
    gj_restitution rest = {0.5, 0.001, 3.0, 0, 0.0, 0.0, 0.0};
    gj_guard guard = {0, 1, INFINITY, INFINITY, 0.0, 1};
    gj_result result;
    double *x, *v;

    for (a = 1; a + 1 < argc; a += 2) {
        const char *key = argv[a], *value = argv[a + 1];
        if (!strcmp(key, "--n")) n = atoll(value);
        else if (!strcmp(key, "--length")) length = atof(value);
        else if (!strcmp(key, "--seed")) seed = strtoull(value, NULL, 10);
        else if (!strcmp(key, "--t")) t = atof(value);
        else if (!strcmp(key, "--r0")) rest.r0 = atof(value);
        else if (!strcmp(key, "--delta")) rest.delta = atof(value);
        else if (!strcmp(key, "--sigma")) rest.sigma = strtod(value, NULL);
        else if (!strcmp(key, "--arity")) arity = atoi(value);
        else if (!strcmp(key, "--warmup-t")) warmup = atof(value);
        else {
            fprintf(stderr, "granular_heap: unknown option %s\n", key);
            return 2;
        }
    }
    if (a != argc || n < 2 || (arity != 2 && arity != 4) || !(t >= 0) || !(warmup >= 0) || !(rest.sigma > 0)) {
        fprintf(stderr, "granular_heap: bad arguments (see the header of granular_heap.c)\n");
        return 2;
    }
    if (length <= 0) length = (double)n;
    rest.step = isinf(rest.sigma);

    stream = seed;
    x = (double *)malloc((size_t)n * sizeof(double));
    v = (double *)malloc((size_t)n * sizeof(double));
    for (i = 0; i < n; ++i) x[i] = length * uniform(&stream);
    qsort(x, (size_t)n, sizeof(double), by_value);
    for (i = 0; i < n; i += 2) {
        double radius = sqrt(-2.0 * log1p(-uniform(&stream))), angle = 2.0 * M_PI * uniform(&stream);
        v[i] = radius * cos(angle);
        if (i + 1 < n) v[i + 1] = radius * sin(angle);
    }
    for (i = 0; i < n; ++i) mean += v[i];
    mean /= (double)n;
    for (i = 0; i < n; ++i) v[i] -= mean;

    if (warmup > 0) result = gj_evolve(arity, n, length, x, v, NULL, warmup, &rest, &guard);
    start = now(CLOCK_MONOTONIC);
    cpu_start = now(CLOCK_PROCESS_CPUTIME_ID);
    result = gj_evolve(arity, n, length, x, v, NULL, t, &rest, &guard);
    wall = now(CLOCK_MONOTONIC) - start;
    cpu = now(CLOCK_PROCESS_CPUTIME_ID) - cpu_start;
    printf("{\"program\": \"granular_heap\", \"heap_arity\": %d, \"n\": %lld, \"length\": %.17g, "
           "\"seed\": %llu, \"warmup_t\": %.17g, \"t\": %.17g, \"r0\": %.17g, \"delta\": %.17g, \"sigma\": %s%.17g%s, "
           "\"collisions\": %lld, \"contacts\": %lld, \"status\": %d, \"wall_seconds\": %.6f, "
           "\"cpu_seconds\": %.6f, \"collisions_per_second\": %.6g, \"collisions_per_cpu_second\": %.6g}\n",
           arity, (long long)n, length, (unsigned long long)seed, warmup, t, rest.r0,
           rest.delta, rest.step ? "\"" : "", rest.step ? INFINITY : rest.sigma, rest.step ? "\"" : "",
           (long long)result.collisions, (long long)result.contacts, result.status, wall, cpu,
           result.collisions / wall, result.collisions / cpu);
    free(x), free(v);
    return result.status == GJ_OK ? 0 : 1;
}
