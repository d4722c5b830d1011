/*
 * Host-only timing harness of `groundstation bench firmware`: the time of each hg_track
 * call, measured in C around the bare call (no binding in between).
 *
 *     time_track BUNDLE LEAD UNLOADED HOOK_MASS GRAVITY THRUST_MIN THRUST_MAX
 *                TORQUE_X TORQUE_Y TORQUE_Z SHIFT_X SHIFT_Y SHIFT_Z RATE_X RATE_Y RATE_Z
 *
 * BUNDLE is a file holding one encoded bundle; the numbers fill hg_tracking and hg_limits
 * (hg_core.h). Standard input holds the ticks, each a plan time (f64) and the estimate xi
 * (16 f32), native byte order. The ticks are run once untimed (warm caches), then once
 * timed. Standard output: the timer's own cost (i64 ns, the median of back-to-back clock
 * reads), then per tick the time of its hg_track call (i64 ns, clock reads included) and
 * its u (4 f32). Exit status 2 for bad arguments or input, 3 for a refused bundle, one that
 * borrows its gains (G = 0: it has none of its own) or a failed tick, with the reason on
 * standard error.
 */
#define _POSIX_C_SOURCE 199309L

#include "hg_core.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define TICK_BYTES (sizeof(double) + HG_STATES * sizeof(float))
#define TIMER_SAMPLES 1001

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + (int64_t)ts.tv_nsec;
}

static int by_value(const void *a, const void *b)
{
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

/* The whole of `stream`, its length in *length; NULL if it cannot be read. */
static uint8_t *read_all(FILE *stream, size_t *length)
{
    size_t size = 1 << 16, used = 0, got;
    uint8_t *data = malloc(size);
    while (data != NULL && (got = fread(data + used, 1, size - used, stream)) > 0) {
        used += got;
        if (used == size) {
            uint8_t *bigger = realloc(data, size * 2);
            if (bigger == NULL) {
                free(data);
                return NULL;
            }
            data = bigger;
            size *= 2;
        }
    }
    *length = used;
    return data;
}

static int64_t timer_cost(void)
{
    int64_t samples[TIMER_SAMPLES];
    unsigned i;
    for (i = 0; i < TIMER_SAMPLES; ++i) {
        int64_t start = now_ns();
        samples[i] = now_ns() - start;
    }
    qsort(samples, TIMER_SAMPLES, sizeof samples[0], by_value);
    return samples[TIMER_SAMPLES / 2];
}

int main(int argc, char **argv)
{
    double numbers[15];
    hg_bundle bundle;
    hg_tracking tracking;
    hg_limits limits;
    hg_status status;
    uint8_t *blob, *ticks;
    size_t blob_length, ticks_length, count, i, pass;
    int64_t *times, cost;
    float *outputs;
    FILE *file;
    if (argc != 17) {
        fprintf(stderr, "usage: %s BUNDLE LEAD UNLOADED HOOK_MASS GRAVITY THRUST_MIN "
                "THRUST_MAX TORQUE_X TORQUE_Y TORQUE_Z SHIFT_X SHIFT_Y SHIFT_Z RATE_X "
                "RATE_Y RATE_Z < ticks\n", argv[0]);
        return 2;
    }
    for (i = 0; i < 15; ++i) {
        numbers[i] = strtod(argv[2 + i], NULL);
    }
    file = fopen(argv[1], "rb");
    blob = file == NULL ? NULL : read_all(file, &blob_length);
    ticks = read_all(stdin, &ticks_length);
    if (file != NULL) {
        fclose(file);
    }
    if (blob == NULL || ticks == NULL || ticks_length % TICK_BYTES != 0) {
        fprintf(stderr, "cannot read the bundle or whole ticks\n");
        return 2;
    }
    status = hg_bundle_decode(blob, blob_length, &bundle);
    if (status != HG_OK) {
        fprintf(stderr, "bundle refused: %s\n", hg_status_name(status));
        return 3;
    }
    if (hg_bundle_borrows_gains(&bundle)) {
        fprintf(stderr, "bundle borrows its gains: none to track with on its own\n");
        return 3;
    }
    memset(&tracking, 0, sizeof tracking);
    tracking.feedforward_lead = numbers[0];
    tracking.unloaded = numbers[1] != 0.0;
    tracking.hook_mass = (float)numbers[2];
    tracking.gravity = (float)numbers[3];
    limits.thrust_min = (float)numbers[4];
    limits.thrust_max = (float)numbers[5];
    for (i = 0; i < 3; ++i) {
        limits.torque_max[i] = (float)numbers[6 + i];
        tracking.shift[i] = (float)numbers[9 + i];
        tracking.shift_rate[i] = (float)numbers[12 + i];
    }
    count = ticks_length / TICK_BYTES;
    times = malloc(count * sizeof *times + 1);
    outputs = malloc(count * HG_INPUTS * sizeof *outputs + 1);
    if (times == NULL || outputs == NULL) {
        fprintf(stderr, "out of memory\n");
        return 2;
    }
    for (pass = 0; pass < 2; ++pass) {
        for (i = 0; i < count; ++i) {
            const uint8_t *record = ticks + i * TICK_BYTES;
            float xi[HG_STATES];
            double t;
            int64_t start;
            memcpy(&t, record, sizeof t);
            memcpy(xi, record + sizeof t, sizeof xi);
            start = now_ns();
            status = hg_track(&bundle, &tracking, &limits, t, xi, outputs + HG_INPUTS * i);
            times[i] = now_ns() - start;
            if (status != HG_OK) {
                fprintf(stderr, "tick %lu: %s\n", (unsigned long)i, hg_status_name(status));
                return 3;
            }
        }
    }
    cost = timer_cost();
    fwrite(&cost, sizeof cost, 1, stdout);
    for (i = 0; i < count; ++i) {
        fwrite(times + i, sizeof times[i], 1, stdout);
        fwrite(outputs + HG_INPUTS * i, sizeof(float), HG_INPUTS, stdout);
    }
    free(times);
    free(outputs);
    free(blob);
    free(ticks);
    return fflush(stdout) == 0 ? 0 : 2;
}
