/* Initial states for the C programs of benchmarks/c: the paper's initial
 * condition from an own generator, or one realization read from a file.
 *
 * paper_state: N positions uniform on [0, L), sorted; velocities standard normal
 * minus their mean (splitmix64 and Box-Muller, so the sample differs from
 * granjax's, the statistics do not).
 * read_state: N positions (unwrapped ring coordinates, as granjax's State holds
 * them: non-decreasing, x_{N-1} <= x_0 + L) then N velocities, raw
 * native-endian float64 (granjax.bench.granular.start_state writes them).
 */
#ifndef GRANJAX_RING_STATE_H
#define GRANJAX_RING_STATE_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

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

static void paper_state(int64_t n, double length, uint64_t seed, double *x, double *v) {
    uint64_t stream = seed;
    double mean = 0;
    int64_t i;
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
}

/* 0 on success; -1 (and a message on stderr) if the file does not hold 2 n values. */
static int read_state(const char *path, int64_t n, double *x, double *v) {
    FILE *file = fopen(path, "rb");
    size_t got = file ? fread(x, sizeof(double), (size_t)n, file) + fread(v, sizeof(double), (size_t)n, file) : 0;
    if (file) fclose(file);
    if (got == 2 * (size_t)n) return 0;
    fprintf(stderr, "%s does not hold %lld positions and velocities\n", path, (long long)n);
    return -1;
}

#endif
