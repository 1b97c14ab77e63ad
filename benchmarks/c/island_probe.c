/* How much of a sigma = inf run an island engine would skip.
 *
 * With a step restitution (r = 1 below |v_rel| = delta, r0 above), a contiguous
 * run of particles whose velocities span less than delta (an "island") only
 * collides elastically inside: an elastic collision of equal masses swaps the
 * two velocities, so the run keeps its velocity multiset and its span. Inside an
 * island the particles are free ghosts; only collisions across island
 * boundaries change anything. This probe follows the native kernel's own event
 * loop (gj_evolve, through its GJ_AFTER_COLLISION hook) on one realization and
 * keeps the partition into islands as an island engine would:
 * - a collision inside an island is counted (and must be elastic);
 * - after a collision across a boundary, a particle whose island would span
 *   delta or more splits off as an island of its own, and neighbouring islands
 *   whose union spans less than delta merge (greedily around the boundary).
 * It starts from the greedy partition of the ring and prints one JSON line per
 * interval: collisions, those inside islands (of them inelastic: none, and at
 * an island's end particle: a change of its leading or trailing ghost), boundary
 * collisions (of them inelastic), merges (with the particles on their smaller
 * sides), splits, the number of islands at the end with their
 * particle-weighted mean size, and the particle rows this bookkeeping reads per
 * boundary collision when each island is a plain run (its O(size) cost).
 *
 *   island_probe [--n 20000] [--length L=N] [--seed 0] [--r0 0.5] [--delta 0.004]
 *                [--state FILE] --times t1 t2 ...
 *
 * Build: cc -O2 -o island_probe island_probe.c -lm
 */
#include <string.h>

#include "ring_state.h"

static void island_collision(int64_t i, int64_t j, double r, const void *rows);
#define GJ_AFTER_COLLISION(i, j, r, rows) island_collision((i), (j), (r), (rows))
#include "../../granjax/granular/native/island_core.h"

/* An island is the run of `size` particles from `first` (ring indices, may wrap);
 * its id is its first particle, so island[i] names particle i's run. */
static struct {
    int64_t n, *island, *size;
    double delta;
    int64_t inside, inside_inelastic, inside_at_ends, boundary, boundary_inelastic, merges, merged_smaller, splits,
        reads;
} g;

static int64_t next_of(int64_t i) { return i + 1 == g.n ? 0 : i + 1; }
static int64_t previous_of(int64_t i) { return i == 0 ? g.n - 1 : i - 1; }

static double span(const gj_particle *rows, int64_t first, int64_t size) {
    double low = INFINITY, high = -INFINITY;
    int64_t c, i;
    for (c = 0, i = first; c < size; ++c, i = next_of(i)) {
        low = fmin(low, rows[i].v);
        high = fmax(high, rows[i].v);
    }
    g.reads += size;
    return high - low;
}

static void make_island(int64_t first, int64_t size) {
    int64_t c, i;
    for (c = 0, i = first; c < size; ++c, i = next_of(i)) g.island[i] = first;
    g.size[first] = size;
    g.reads += size;
}

/* Merge island `left` with the island to its right if their union spans less than delta. */
static int merged(const gj_particle *rows, int64_t left) {
    int64_t right = g.island[(left + g.size[left]) % g.n], size = g.size[left] + g.size[right];
    if (right == left || span(rows, left, size) >= g.delta) return 0;
    g.merged_smaller += g.size[left] < g.size[right] ? g.size[left] : g.size[right];
    make_island(left, size);
    ++g.merges;
    return 1;
}

static void island_collision(int64_t i, int64_t j, double r, const void *data) {
    const gj_particle *rows = (const gj_particle *)data;
    int64_t left = g.island[i], right = g.island[j];
    if (left == right) {
        ++g.inside;
        g.inside_inelastic += r != 1.0;
        g.inside_at_ends += i == left || j == (left + g.size[left] - 1) % g.n;
        return;
    }
    ++g.boundary;
    g.boundary_inelastic += r != 1.0;
    /* i ends its island, j starts its own */
    if (span(rows, left, g.size[left]) >= g.delta) {
        make_island(left, g.size[left] - 1);
        make_island(i, 1);
        ++g.splits;
    }
    if (span(rows, right, g.size[right]) >= g.delta) {
        make_island(next_of(j), g.size[right] - 1);
        make_island(j, 1);
        ++g.splits;
    }
    while (merged(rows, g.island[i]) || merged(rows, g.island[previous_of(g.island[i])]) ||
           merged(rows, g.island[j])) {
    }
}

int main(int argc, char **argv) {
    int64_t n = 20000, i, a;
    double length = -1, from = 0;
    uint64_t seed = 0;
    const char *state = NULL;
    gj_law law = {0.5, 0.004, INFINITY, 1, 0.0, 0.0, 0.0};
    gj_guard guard = {0, 1, INFINITY, INFINITY, 0.0, 1};
    double *x, *v;
    int times = 0;
    for (a = 1; a < argc && strcmp(argv[a], "--times"); a += 2) {
        const char *key = argv[a], *value = a + 1 < argc ? argv[a + 1] : "";
        if (!strcmp(key, "--n")) n = atoll(value);
        else if (!strcmp(key, "--length")) length = atof(value);
        else if (!strcmp(key, "--seed")) seed = strtoull(value, NULL, 10);
        else if (!strcmp(key, "--r0")) law.r0 = atof(value);
        else if (!strcmp(key, "--delta")) law.delta = atof(value);
        else if (!strcmp(key, "--state")) state = value;
        else {
            fprintf(stderr, "island_probe: unknown option %s\n", key);
            return 2;
        }
    }
    times = a < argc ? argc - a - 1 : 0;
    if (n < 2 || times < 1 || !(law.delta > 0) || !(law.r0 >= 0 && law.r0 < 1)) {
        fprintf(stderr, "island_probe: bad arguments (see the header of island_probe.c)\n");
        return 2;
    }
    if (length <= 0) length = (double)n;
    x = (double *)malloc((size_t)n * sizeof(double));
    v = (double *)malloc((size_t)n * sizeof(double));
    g.island = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    g.size = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    g.n = n;
    g.delta = law.delta;
    if (!state)
        paper_state(n, length, seed, x, v);
    else if (read_state(state, n, x, v))
        return 2;
    for (i = 0; i < n; i += g.size[i]) make_island(i, ig_run_end(n, v, i, law.delta) - i);
    for (a = argc - times; a < argc; ++a) {
        const double to = atof(argv[a]);
        int64_t islands = 0;
        double weighted = 0;
        gj_result result;
        g.inside = g.inside_inelastic = g.inside_at_ends = g.boundary = g.boundary_inelastic = g.merges = 0;
        g.merged_smaller = g.splits = g.reads = 0;
        result = gj_evolve(2, n, length, x, v, NULL, to - from, &law, &guard);
        for (i = 0; i < n; ++i)
            if (g.island[i] == i) {
                ++islands;
                weighted += (double)g.size[i] * (double)g.size[i] / (double)n;
            }
        printf("{\"program\": \"island_probe\", \"n\": %lld, \"seed\": %llu, \"sample\": \"%s\", \"r0\": %.17g, "
               "\"delta\": %.17g, \"from\": %.17g, \"to\": %.17g, \"collisions\": %lld, \"inside\": %lld, "
               "\"inside_inelastic\": %lld, \"inside_at_ends\": %lld, \"boundary\": %lld, \"boundary_inelastic\": %lld, "
               "\"merges\": %lld, \"merged_smaller\": %lld, \"splits\": %lld, \"islands\": %lld, \"mean_island_size\": %.1f, \"reads_per_boundary\": %.1f}\n",
               (long long)n, (unsigned long long)seed, state ? "file" : "own", law.r0, law.delta, from, to,
               (long long)result.collisions, (long long)g.inside,
               (long long)g.inside_inelastic, (long long)g.inside_at_ends, (long long)g.boundary,
               (long long)g.boundary_inelastic, (long long)g.merges, (long long)g.merged_smaller, (long long)g.splits, (long long)islands, weighted,
               g.boundary ? (double)g.reads / (double)g.boundary : 0.0);
        from = to;
    }
    free(x), free(v), free(g.island), free(g.size);
    return 0;
}
