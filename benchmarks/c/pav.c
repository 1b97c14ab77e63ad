/* Sequential pool-adjacent-violators baseline for the sticky gas on a ring.
 *
 * Reads nothing: draws the paper's initial condition (N uniform positions on
 * [0, L) sorted, standard normal velocities with the mean removed, L = N) with
 * its own generator, free-streams to time t, and projects the periodic sequence
 * y_{i+kN} = y_i + kL onto non-decreasing sequences by one stack-based PAV pass
 * over the window of 3N values (y - L, y, y + L), keeping the middle copy
 * (exact: the periodic blocks are shorter than N). Prints one JSON line with the
 * time of the projection only (free streaming included, set-up excluded).
 *
 * usage: pav N T REPEATS
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static uint64_t rng_state = 0x9e3779b97f4a7c15ULL;

static double uniform(void) { /* splitmix64 */
    uint64_t z = (rng_state += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    z ^= z >> 31;
    return (z >> 11) * 0x1.0p-53;
}

static int compare(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* Project x + t v (periodic, period L) in place into xo, vo. Returns blocks in
 * the middle copy. Work arrays: sum, mass, vsum of size 3n. */
static long project(long n, double length, double t, const double *x, const double *v,
                    double *xo, double *vo, double *sum, long *mass, double *vsum) {
    long top = -1;
    for (long k = 0; k < 3 * n; k++) {
        long i = k % n;
        double y = x[i] + t * v[i] + (double)(k / n - 1) * length;
        top++;
        sum[top] = y;
        mass[top] = 1;
        vsum[top] = v[i];
        while (top > 0 && sum[top - 1] * mass[top] >= sum[top] * mass[top - 1]) {
            sum[top - 1] += sum[top];
            mass[top - 1] += mass[top];
            vsum[top - 1] += vsum[top];
            top--;
        }
    }
    long k = 0, blocks = 0;
    for (long b = 0; b <= top; b++) {
        double position = sum[b] / mass[b], velocity = vsum[b] / mass[b];
        for (long j = 0; j < mass[b]; j++, k++) {
            if (k >= n && k < 2 * n) {
                xo[k - n] = position;
                vo[k - n] = velocity;
            }
        }
        if (k - mass[b] >= n && k - mass[b] < 2 * n) blocks++;
    }
    return blocks;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s N T REPEATS\n", argv[0]);
        return 2;
    }
    long n = atol(argv[1]);
    double t = atof(argv[2]);
    int repeats = atoi(argv[3]);
    double length = (double)n;
    double *x = malloc(n * sizeof *x), *v = malloc(n * sizeof *v);
    double *xo = malloc(n * sizeof *xo), *vo = malloc(n * sizeof *vo);
    double *sum = malloc(3 * n * sizeof *sum), *vsum = malloc(3 * n * sizeof *vsum);
    long *mass = malloc(3 * n * sizeof *mass);
    double mean = 0;
    for (long i = 0; i < n; i++) x[i] = length * uniform();
    qsort(x, n, sizeof *x, compare);
    for (long i = 0; i < n; i += 2) { /* Box-Muller */
        double r = sqrt(-2 * log(1 - uniform())), a = 2 * M_PI * uniform();
        v[i] = r * cos(a);
        if (i + 1 < n) v[i + 1] = r * sin(a);
    }
    for (long i = 0; i < n; i++) mean += v[i] / n;
    for (long i = 0; i < n; i++) v[i] -= mean;
    double best = INFINITY;
    long blocks = 0;
    for (int r = 0; r < repeats; r++) {
        double start = now();
        blocks = project(n, length, t, x, v, xo, vo, sum, mass, vsum);
        double elapsed = now() - start;
        if (elapsed < best) best = elapsed;
    }
    printf("{\"engine\": \"c_pav\", \"n\": %ld, \"realizations\": 1, \"t\": %g, "
           "\"wall_seconds\": %.6g, \"timing\": \"min of %d\", \"clusters\": %ld}\n",
           n, t, best, repeats, blocks);
    return 0;
}
