"""The island engine's two structures (native/island_tree.h) on their own,
against brute force: the kinetic tournament's end ghosts, velocity span and
certificates, and the rank counter's counts."""
import shutil

import pytest

from test_native import run_c_program

C_TOURNAMENT = r"""
#include "island_tree.h"
#include <stdio.h>

enum { M = 40 };
static double x0[M], v[M];
static int64_t rank[M], uid[M], count, trial, next_uid;
static it_tree t;
static const it_lines g = {x0, v, rank};

static uint64_t seed = 88172645463325252ull;
static uint64_t draw(void) { /* xorshift64 */
    seed ^= seed << 13, seed ^= seed >> 7, seed ^= seed << 17;
    return seed;
}
static int64_t below(int64_t k) { return (int64_t)(draw() % (uint64_t)k); }
static double uniform(void) { return (double)(draw() >> 11) * 0x1.0p-53; }

static void fail(const char *what, double s) {
    fprintf(stderr, "%s (trial %lld, s = %.17g, %lld ghosts)\n", what, (long long)trial, s, (long long)count);
    exit(1);
}

/* Comoving ghosts keep their order, so ranks by (x0, uid) order every comoving
 * pair by position at every time, copies by uid; ranks are compared only
 * between comoving ghosts, so numbering them again changes no comparison. */
static void number_ranks(void) {
    int64_t c, d;
    for (c = 0; c < count; ++c) {
        rank[c] = 0;
        for (d = 0; d < count; ++d) rank[c] += x0[d] < x0[c] || (x0[d] == x0[c] && uid[d] < uid[c]);
    }
}

/* A ghost at position `at` at time s: velocities 0 or 1 keep every time and
 * position on the grid of the start (closing speeds are all 1) in the exact
 * trials; normal velocities in the generic ones. */
static void line(int64_t c, double s, int exact) {
    if (count > 1 && uniform() < 0.25) { /* a copy of another ghost: the same line */
        const int64_t d = (c + 1 + below(count - 1)) % count;
        x0[c] = x0[d], v[c] = v[d];
    } else if (exact) {
        v[c] = (double)below(2), x0[c] = (double)below(64) / 8 - v[c] * s;
    } else {
        v[c] = sqrt(-2.0 * log(1.0 - uniform())) * cos(6.283185307179586 * uniform());
        x0[c] = 8.0 * uniform() - v[c] * s;
    }
    uid[c] = next_uid++;
}

/* Ghost a is ahead of ghost b just after time s: by position, then velocity
 * (the faster one is ahead once they part), then rank (copies). */
static int ahead_after(int64_t a, int64_t b, double s) {
    const double xa = it_at(g, a, s), xb = it_at(g, b, s);
    if (xa != xb) return xa > xb;
    if (v[a] != v[b]) return v[a] > v[b];
    return rank[a] > rank[b];
}

/* The tournament's root against every ghost compared with every other at time
 * s (the order just after s), its velocity span, and no certificate in the past;
 * 0 where two ghosts that are not comoving are within 1e-9 of each other in a
 * generic trial (rounding, not the rule, would decide their order), else 1. */
static int check(double s, int exact) {
    int side;
    double lo = INFINITY, hi = -INFINITY;
    int64_t c, d;
    for (c = 0; c < count && !exact; ++c)
        for (d = 0; d < c; ++d)
            if (v[c] != v[d] && fabs(it_at(g, c, s) - it_at(g, d, s)) < 1e-9) return 0;
    for (side = -1; side <= 1; side += 2) {
        int64_t end = 0;
        for (c = 1; c < count; ++c)
            if (side > 0 ? ahead_after(c, end, s) : ahead_after(end, c, s)) end = c;
        if (it_end(&t, side) != end) fail(side > 0 ? "the leading ghost is not the root's" : "the trailing ghost is not the root's", s);
    }
    for (c = 0; c < count; ++c) lo = fmin(lo, v[c]), hi = fmax(hi, v[c]);
    if (t.node[1].vmin != lo || t.node[1].vmax != hi) fail("the root's velocity span is not the ghosts'", s);
    if (!(it_due(&t) >= s)) fail("a certificate in the past", s);
    return 1;
}

/* The ends between s and the next certificate are those just after s: checked at
 * seven times in between, where no certificate is due. */
static int64_t check_until_due(double s, int exact) {
    const double due = it_due(&t), span = isinf(due) ? 1.0 : due - s;
    int64_t k, checked = 0;
    for (k = 1; k < 8; ++k) checked += check(s + span * k / 8, exact);
    return checked;
}

static void push(double s, int exact) {
    line(count, s, exact);
    ++count;
    number_ranks();
    if ((count == 1 ? it_start(&t, g, s) : it_push(&t, g, count - 1, s)) < 0) fail("no memory", s);
}

int main(void) {
    int64_t fires = 0, simultaneous = 0, checks = 0, largest = 0;
    for (trial = 0; trial < 3000; ++trial) {
        const int exact = trial % 2 == 0;
        double s = 0.0;
        int64_t step, c;
        count = 0;
        if (trial % 50 == 0) { /* a fresh tree now and then; else an island that starts over */
            free(t.node);
            t.node = NULL, t.cap = t.room = 0;
        } else {
            it_clear(&t);
        }
        push(s, exact);
        for (step = 0; step < 80 && s < 64; ++step) { /* positions rounded far below 1e-9 */
            const int64_t op = below(8);
            if (op < 3 && isfinite(it_due(&t))) { /* the next certificates, all that are due at once */
                const double due = it_due(&t);
                int64_t at_once = 0;
                s = due;
                while (it_due(&t) == s) {
                    it_fire(&t, g, s);
                    if (++at_once > 4 * M * M) fail("certificates fall due at s for ever", s);
                }
                fires += at_once, simultaneous += at_once > 1;
            } else if (op < 5 && count < M) { /* a ghost joins */
                push(s, exact);
            } else if (op == 5 && count > 1) { /* one leaves: the last slot moves into its slot */
                c = below(count);
                --count;
                x0[c] = x0[count], v[c] = v[count], uid[c] = uid[count];
                number_ranks();
                if (c < count) it_set(&t, g, c, 1, s);
                it_set(&t, g, count, 0, s);
            } else if (op == 6) { /* a slot takes a new ghost (a take-over) */
                c = below(count);
                line(c, s, exact);
                number_ranks();
                it_set(&t, g, c, 1, s);
            } else { /* time passes to a point before the next certificate */
                const double due = it_due(&t);
                if (isinf(due)) s += 0.5;
                else if (!exact) s += (due - s) / 2;
                else if (due - s > 0.125) s += 0.125;
            }
            checks += check(s, exact) + check_until_due(s, exact);
            if (count > largest) largest = count;
        }
    }
    printf("%lld %lld %lld %lld ", (long long)checks, (long long)fires, (long long)simultaneous, (long long)largest);
    /* a leaf that claims a certificate due at s = 1: the fire finds none and says so */
    count = 0;
    push(0.0, 1), push(0.0, 1);
    t.node[t.cap].due = t.node[1].due = 1.0;
    printf("%d\n", it_fire(&t, g, 1.0));
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_tournament_holds_the_end_ghosts_of_every_state_it_passes_through(tmp_path):
    """3000 trials of 80 steps on up to 40 ghosts: certificates fired in time order
    (all that fall due at once), ghosts that join, leave (the last slot moving into
    theirs) and take a slot over, the tree doubled, cleared and started over. After every
    step, and at seven times between certificates, the root's leading and trailing
    ghosts are those of a comparison of every pair (by position, then velocity,
    then rank), and its velocity span the ghosts'. Half the trials have velocities 0 and 1 and positions on a grid of
    1/8, so every time and position is exact: copies and ghosts passing one point
    together are common, and a tie is decided by the rule, not by rounding."""
    checks, fires, simultaneous, largest, broken = (int(word) for word in run_c_program(tmp_path, C_TOURNAMENT))
    assert checks > 1_200_000 and fires > 30_000 and simultaneous > 8_000 and largest == 40
    assert broken == -1  # a due time with no certificate behind it is refused, not fired for ever


C_RANKS = r"""
#include "island_tree.h"
#include <stdio.h>

static uint64_t seed = 88172645463325252ull;
static uint64_t draw(void) { /* xorshift64 */
    seed ^= seed << 13, seed ^= seed >> 7, seed ^= seed << 17;
    return seed;
}
static int64_t below(int64_t k) { return (int64_t)(draw() % (uint64_t)k); }

enum { M = 300 };
static int64_t held[M], count, lo, hi, step;
static it_ranks q;

static void fail(const char *what, int64_t rank) {
    fprintf(stderr, "%s (step %lld, rank %lld, counter %lld + %lld)\n", what, (long long)step, (long long)rank,
            (long long)q.origin, (long long)q.size);
    exit(1);
}

/* Above and below every held rank, the island's range one beyond either end, the
 * counter's first and last ranks and ranks outside it, against counting. */
static int64_t check(void) {
    int64_t probes[M + 6], n = 0, k, c, checked = 0;
    for (c = 0; c < count; ++c) probes[n++] = held[c];
    probes[n++] = lo - 1, probes[n++] = hi + 1, probes[n++] = q.origin, probes[n++] = q.origin + q.size - 1;
    probes[n++] = q.origin - 1 - below(5), probes[n++] = q.origin + q.size + below(5);
    if (q.total != count) fail("the total is not the members", -1);
    for (k = 0; k < n; ++k) {
        int64_t above = 0, under = 0;
        for (c = 0; c < count; ++c) above += held[c] > probes[k], under += held[c] < probes[k];
        if (it_ranks_above(&q, probes[k]) != above) fail("members above a rank miscounted", probes[k]);
        if (it_ranks_below(&q, probes[k]) != under) fail("members below a rank miscounted", probes[k]);
        ++checked;
    }
    return checked;
}

/* Room for lo .. hi, keeping the counts. */
static void cover(void) {
    if (it_ranks_cover(&q, lo, hi) < 0) fail("no memory", -1);
}

int main(void) {
    int64_t checked = 0, grown = 0, largest = 0, size = 0, c;
    lo = hi = 0, held[count++] = 0;
    cover();
    it_ranks_add(&q, 0, 1);
    for (step = 0; step < 200000; ++step) {
        const int64_t op = below(10);
        if (op < 4 && count < M) { /* a member arrives at an end: the next rank beyond it */
            const int64_t rank = op % 2 ? ++hi : --lo;
            cover();
            held[count++] = rank;
            it_ranks_add(&q, rank, 1);
        } else if (op < 8 && count > 1) { /* one leaves */
            c = below(count);
            it_ranks_add(&q, held[c], -1);
            held[c] = held[--count];
        } else if (op == 8 && hi - lo + 1 > 4 * count + 64) { /* the ranks are numbered again */
            int64_t d, order[M];
            for (c = 0; c < count; ++c) {
                order[c] = 0;
                for (d = 0; d < count; ++d) order[c] += held[d] < held[c];
            }
            memcpy(held, order, sizeof(int64_t) * (size_t)count);
            lo = 0, hi = count - 1;
            it_ranks_restart(&q, 0);
            cover();
            for (c = 0; c < count; ++c) it_ranks_add(&q, held[c], 1);
        } else { /* a rank outside the counter changes nothing */
            it_ranks_add(&q, q.origin + q.size + below(3), 1);
            it_ranks_add(&q, q.origin - 1 - below(3), -1);
        }
        grown += q.size != size, size = q.size;
        if (count > largest) largest = count;
        if (step % 7 == 0) checked += check();
    }
    printf("%lld %lld %lld\n", (long long)checked, (long long)grown, (long long)largest);
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_rank_counter_counts_the_members_above_and_below_every_rank(tmp_path):
    """200000 steps on up to 300 members: arrivals at either end with the next rank
    beyond it (the counter grown to cover them, keeping its counts), departures,
    ranks numbered again 0 .. m - 1 when they are sparse (the counter started
    over), and ranks outside the counter added (which changes nothing). Every
    seventh step, the members above and below every held rank, the ranks one
    beyond the island's, the counter's first and last, and ranks outside it are
    the counts of a scan."""
    checked, grown, largest = (int(word) for word in run_c_program(tmp_path, C_RANKS))
    assert checked > 1_000_000 and grown > 100 and largest > 100
