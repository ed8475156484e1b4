/* bench: time per step of each filter of sandlash's C API on a CSV record.
 *
 *     build/bench REPEATS < data.csv
 *
 * reads u and y (as build/estimate does: columns u and y or y_1 .. y_p, empty or NaN =
 * missing) into memory, then for each of mkf, skf, kf, ukf starts the filter from the
 * model's prior and steps it over the record REPEATS times; prints one line per
 * method, "METHOD NS_PER_STEP" (the fastest pass), and the state sizes
 * ("model_bytes B", "filter_bytes B"). The record's memory is the only allocation,
 * made before any timing. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "sandlash.h"
#include "model.h"

#define P SANDLASH_MODEL_P

static double model_buf[SANDLASH_MODEL_BYTES / sizeof(double)];
static double filter_buf[SANDLASH_FILTER_BYTES / sizeof(double)];

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void check(SandlashStatus s, const char *what) {
    if (s != SANDLASH_STATUS_OK) {
        fprintf(stderr, "bench: %s: %s\n", what, sandlash_last_error_message());
        exit(2);
    }
}

int main(int argc, char **argv) {
    int repeats = argc > 1 ? atoi(argv[1]) : 5;
    static char line[65536];
    if (repeats < 1 || !fgets(line, sizeof line, stdin)) {
        fprintf(stderr, "usage: %s REPEATS < data.csv\n", argv[0]);
        return 2;
    }
    /* the columns */
    int u_col = -1, y_col[P], c = 0;
    for (int j = 0; j < P; j++) y_col[j] = -1;
    line[strcspn(line, "\r\n")] = '\0';
    for (char *f = strtok(line, ","); f; f = strtok(NULL, ","), c++) {
        if (strcmp(f, "u") == 0) u_col = c;
        if (P == 1 && strcmp(f, "y") == 0) y_col[0] = c;
        for (int j = 0; j < P; j++) {
            char name[16];
            snprintf(name, sizeof name, "y_%d", j + 1);
            if (strcmp(f, name) == 0) y_col[j] = c;
        }
    }
    size_t cap = 1024, rows = 0;
    sandlash_real *u = malloc(cap * sizeof *u), *y = malloc(cap * P * sizeof *y);
    while (fgets(line, sizeof line, stdin)) {
        if (rows == cap) {
            cap *= 2;
            u = realloc(u, cap * sizeof *u);
            y = realloc(y, cap * P * sizeof *y);
        }
        if (!u || !y) return 2;
        /* split keeping empty fields */
        char *s = line;
        for (c = 0; s; c++) {
            char *comma = strchr(s, ',');
            if (comma) *comma = '\0';
            char *end;
            double x = strtod(s, &end);
            if (end == s) x = NAN;
            if (c == u_col) u[rows] = x;
            for (int j = 0; j < P; j++)
                if (c == y_col[j]) y[rows * P + j] = x;
            s = comma ? comma + 1 : NULL;
        }
        rows++;
    }
    if (u_col < 0 || rows < 2) {
        fprintf(stderr, "bench: expected a column u and at least 2 rows\n");
        return 2;
    }
    check(sandlash_model_build(model_buf, sizeof model_buf), "model");
    static const char *names[] = {"mkf", "skf", "kf", "ukf"};
    for (int m = 0; m < 4; m++) {
        double best = INFINITY, sink = 0.0;
        for (int r = 0; r < repeats; r++) {
            check(sandlash_model_filter_init(filter_buf, sizeof filter_buf, model_buf, m), "init");
            double t0 = now();
            for (size_t k = 1; k < rows; k++)
                check(sandlash_filter_step(filter_buf, model_buf, u[k - 1], &y[k * P], P, NULL), "step");
            double t = now() - t0;
            sandlash_real x[SANDLASH_MODEL_N];
            check(sandlash_filter_x(filter_buf, x, SANDLASH_MODEL_N), "x");
            sink += x[0];
            if (t < best) best = t;
        }
        printf("%s %.1f\n", names[m], 1e9 * best / (double)(rows - 1));
        if (!isfinite(sink)) return 3;
    }
    printf("model_bytes %zu\nfilter_bytes %zu\n", sandlash_model_size(), sandlash_filter_size());
    printf("switched_bytes %zu\nukf_bytes %zu\n", sandlash_filter_size_for(SANDLASH_METHOD_MKF), sandlash_filter_size_for(SANDLASH_METHOD_UKF));
    free(u);
    free(y);
    return 0;
}
