/* estimate: a filter of sandlash's C API (include/sandlash.h) run over a CSV record.
 *
 *     build/estimate METHOD < data.csv > out.csv        METHOD: mkf, skf, kf or ukf
 *
 * data.csv has a header naming the columns u and y (or y_1 .. y_p); other columns
 * (k, t, the states of a simulation) are skipped. An empty or NaN y cell is a missing
 * measurement. out.csv has the header k,xhat1_1,..,xhat2_<n2>,zone,updated and one row
 * per input row: row 0 is the prior, row k the estimate after the step with u(k-1) and
 * y(k), the same rows as `sandlash estimate` (numbers with %.17g; `sandlash_real` is a
 * double, or a float in an f32 build: make REAL=f32).
 *
 * The model is the header MODEL given to make (`sandlash codegen SYSTEM --out axis.h`).
 * Everything the filter holds lives in two static buffers; nothing is allocated. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sandlash.h"
#include "model.h" /* a copy of MODEL (see the Makefile) */

#define N SANDLASH_MODEL_N
#define P SANDLASH_MODEL_P
#define N1 SANDLASH_MODEL_N1
#define N2 SANDLASH_MODEL_N2
#define MAX_LINE 65536
#define MAX_COLUMNS 256

/* the buffers, aligned for any double (SANDLASH_ALIGN is 8) */
static double model_buf[SANDLASH_MODEL_BYTES / sizeof(double)];
static double filter_buf[SANDLASH_FILTER_BYTES / sizeof(double)];

static void die(const char *what, SandlashStatus status) {
    fprintf(stderr, "estimate: %s: %s (%s)\n", what, sandlash_last_error_message(), sandlash_status_name(status));
    exit(2);
}

/* Splits a CSV line in place at the commas (no quoting: numbers only); returns the
 * number of fields. */
static int split(char *line, char **fields) {
    int count = 0;
    char *s = line;
    line[strcspn(line, "\r\n")] = '\0';
    for (;;) {
        if (count == MAX_COLUMNS) return -1;
        fields[count++] = s;
        char *comma = strchr(s, ',');
        if (!comma) break;
        *comma = '\0';
        s = comma + 1;
    }
    return count;
}

/* A number of the record: "" and "nan" give NaN when `missing_ok`, else an error;
 * an infinite number (inf, 1e999) is an error. */
static int number(const char *text, int missing_ok, sandlash_real *out) {
    while (*text == ' ') text++;
    if (*text == '\0') {
        *out = NAN;
        return missing_ok;
    }
    char *end;
    sandlash_real x = (sandlash_real)strtod(text, &end);
    while (*end == ' ') end++;
    if (*end != '\0') return 0;
    if (isinf(x) || (isnan(x) && !missing_ok)) return 0;
    *out = x;
    return 1;
}

static void print_row(long k, const void *filter) {
    sandlash_real x[N];
    int zone, updated;
    SandlashStatus s = sandlash_filter_x(filter, x, N);
    if (s != SANDLASH_STATUS_OK) die("reading x", s);
    s = sandlash_filter_backlash(filter, &zone, NULL, &updated);
    if (s != SANDLASH_STATUS_OK) die("reading the zone", s);
    printf("%ld", k);
    for (int i = 0; i < N; i++) printf(",%.17g", x[i]);
    printf(",%d,%d\n", zone, updated);
}

int main(int argc, char **argv) {
    static const char *names[] = {"mkf", "skf", "kf", "ukf"};
    int method = -1;
    for (int i = 0; argc == 2 && i < 4; i++)
        if (strcmp(argv[1], names[i]) == 0) method = i;
    if (method < 0) {
        fprintf(stderr, "usage: %s METHOD < data.csv > out.csv  (METHOD: mkf, skf, kf or ukf)\n", argv[0]);
        return 2;
    }
    SandlashStatus s = sandlash_model_build(model_buf, sizeof model_buf);
    if (s != SANDLASH_STATUS_OK) die("building the model", s);
    s = sandlash_model_filter_init(filter_buf, sizeof filter_buf, model_buf, method);
    if (s != SANDLASH_STATUS_OK) die("starting the filter", s);

    static char line[MAX_LINE];
    char *fields[MAX_COLUMNS];
    if (!fgets(line, sizeof line, stdin)) {
        fprintf(stderr, "estimate: standard input is empty; expected a CSV header with u and y\n");
        return 2;
    }
    int columns = split(line, fields), u_col = -1, y_col[P];
    for (int j = 0; j < P; j++) y_col[j] = -1;
    for (int c = 0; c < columns; c++) {
        if (strcmp(fields[c], "u") == 0) u_col = c;
        if (P == 1 && strcmp(fields[c], "y") == 0) y_col[0] = c;
        for (int j = 0; j < P; j++) {
            char name[16];
            snprintf(name, sizeof name, "y_%d", j + 1);
            if (strcmp(fields[c], name) == 0) y_col[j] = c;
        }
    }
    if (u_col < 0) {
        fprintf(stderr, "estimate: the header has no column u\n");
        return 2;
    }
    for (int j = 0; j < P; j++)
        if (y_col[j] < 0) {
            if (P == 1) fprintf(stderr, "estimate: the header has no column y\n");
            else fprintf(stderr, "estimate: the header has no column y_%d\n", j + 1);
            return 2;
        }

    printf("k");
    for (int i = 0; i < N1; i++) printf(",xhat1_%d", i + 1);
    for (int i = 0; i < N2; i++) printf(",xhat2_%d", i + 1);
    printf(",zone,updated\n");

    sandlash_real u_prev = 0, y[P];
    long row = 0;
    while (fgets(line, sizeof line, stdin)) {
        if (line[0] == '\n' || line[0] == '\r') continue;
        int got = split(line, fields);
        if (got != columns) {
            fprintf(stderr, "estimate: row %ld has %d fields, expected %d\n", row, got, columns);
            return 2;
        }
        sandlash_real u;
        if (!number(fields[u_col], 0, &u)) {
            fprintf(stderr, "estimate: row %ld, column u: '%s' is not a finite number\n", row, fields[u_col]);
            return 2;
        }
        for (int j = 0; j < P; j++)
            if (!number(fields[y_col[j]], 1, &y[j])) {
                fprintf(stderr, "estimate: row %ld, column y: '%s' is not a finite number or empty/nan (missing)\n", row,
                    fields[y_col[j]]);
                return 2;
            }
        if (row > 0) {
            /* the step from k - 1 to k with u(k-1) and y(k) */
            s = sandlash_filter_step(filter_buf, model_buf, u_prev, y, P, NULL);
            if (s != SANDLASH_STATUS_OK) {
                fprintf(stderr, "estimate: row %ld: %s (%s)\n", row, sandlash_last_error_message(), sandlash_status_name(s));
                return 2;
            }
        }
        print_row(row, filter_buf);
        u_prev = u;
        row++;
    }
    return 0;
}
