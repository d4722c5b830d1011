/*
 * Sanitizer harness of tests/test_firmware_core.py: decodes records from stdin with the core
 * and evaluates every bundle it accepts at the times where the evaluation rule has edges.
 *
 * A record is a u32 little-endian length and that many bytes, each copied into a heap block
 * of exactly its length, so that AddressSanitizer reports any read past it. For each record
 * one line goes to stdout: the decode's hg_status, then (accepted) the number of evaluation
 * calls that did not return HG_OK (for a bundle that borrows its gains: gains and tick that
 * did not return HG_ERR_EMPTY, none being attached), or (refused) whether the zeroed bundle
 * is refused.
 */
#include "hg_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static double break_of(const hg_spline *s, unsigned index)
{
    double value;
    memcpy(&value, s->breaks + 8u * index, sizeof value); /* a little-endian host */
    return value;
}

/* Evaluation calls at time t that failed: reference, gains, load mass, one tick (gains and
 * tick of a borrowing bundle must be refused as empty). */
static int evaluate_at(const hg_bundle *bundle, double t)
{
    float xi[HG_STATES] = {0}, u[HG_INPUTS], gain[HG_GAIN_CHANNELS];
    double mass;
    hg_tracking tracking = {0.03, {0.01f, -0.02f, 0.0f}, {0.1f, 0.0f, 0.0f}, 0.02f, 9.81f, 1};
    const hg_limits limits = {0.0f, 8.0f, {0.3f, 0.3f, 0.3f}};
    hg_status expected = hg_bundle_borrows_gains(bundle) ? HG_ERR_EMPTY : HG_OK;
    int failed = 0;
    failed += hg_reference_at(bundle, t, xi, u) != HG_OK;
    failed += hg_gains_at(bundle, t, gain) != expected;
    failed += hg_load_mass_at(bundle, t, &mass) != HG_OK;
    failed += hg_track(bundle, &tracking, &limits, t, xi, u) != expected;
    return failed;
}

static int exercise(const hg_bundle *bundle)
{
    const hg_spline *splines[2];
    const double ends[6] = {-1.0, 0.0, -1e300, 1e300, -0.0, 1e-300};
    unsigned which, i, k;
    int failed = 0;
    splines[0] = &bundle->reference;
    splines[1] = &bundle->gains;
    for (i = 0; i < 6; ++i) {
        failed += evaluate_at(bundle, ends[i]);
    }
    failed += evaluate_at(bundle, bundle->header.duration);
    failed += evaluate_at(bundle, bundle->header.switch_time);
    for (which = 0; which < 2; ++which) {
        const hg_spline *s = splines[which];
        for (i = 0; s->segments > 0 && i <= s->segments; ++i) { /* no gains: borrowing */
            double b = break_of(s, i);
            failed += evaluate_at(bundle, b);
            failed += evaluate_at(bundle, nextafter(b, -INFINITY));
            failed += evaluate_at(bundle, nextafter(b, INFINITY));
            for (k = 1; i < s->segments && k < 8; ++k) {
                failed += evaluate_at(bundle, b + (break_of(s, i + 1) - b) * k / 8.0);
            }
        }
    }
    return failed;
}

int main(void)
{
    unsigned char prefix[4];
    hg_bundle bundle;
    while (fread(prefix, 1, 4, stdin) == 4) {
        size_t length = (size_t)prefix[0] | ((size_t)prefix[1] << 8) |
                        ((size_t)prefix[2] << 16) | ((size_t)prefix[3] << 24);
        unsigned char *data = malloc(length > 0 ? length : 1);
        hg_status status;
        if (data == NULL || fread(data, 1, length, stdin) != length) {
            free(data);
            return 2;
        }
        status = hg_bundle_decode(data, length, &bundle);
        if (status == HG_OK) {
            printf("%d %d\n", (int)status, exercise(&bundle));
        } else {
            float gain[HG_GAIN_CHANNELS];
            printf("%d %d\n", (int)status, hg_gains_at(&bundle, 0.0, gain) == HG_ERR_EMPTY);
        }
        free(data);
    }
    return 0;
}
