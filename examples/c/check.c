/* check: the C API's refusals and the tracker, seen from C (the struct layouts and
 * the enums of include/sandlash.h against the library). Prints one line per check,
 * "ok NAME" or "FAIL NAME: ..."; exits 1 on a failure. tests/test_ffi_c.py runs it. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "sandlash.h"
#include "model.h"

#define N SANDLASH_MODEL_N
#define P SANDLASH_MODEL_P

static double model_buf[SANDLASH_MODEL_BYTES / sizeof(double)];
static double filter_buf[SANDLASH_FILTER_BYTES / sizeof(double)];
static double never_initialised[SANDLASH_FILTER_BYTES / sizeof(double)];
static int failures = 0;

static void expect(const char *name, SandlashStatus got, SandlashStatus want, const char *message_part) {
    const char *msg = sandlash_last_error_message();
    if (got != want || (message_part && !strstr(msg, message_part))) {
        printf("FAIL %s: status %d (%s), expected %d; message '%s'\n", name, (int)got, sandlash_status_name(got), (int)want, msg);
        failures++;
    } else {
        printf("ok %s\n", name);
    }
}

int main(void) {
    sandlash_real x0[N], p0[N * N], y[P], x[N];
    for (int i = 0; i < N; i++) x0[i] = 0.0;
    for (int i = 0; i < N * N; i++) p0[i] = (i % (N + 1) == 0) ? 1.0 : 0.0;
    for (int j = 0; j < P; j++) y[j] = NAN;

    expect("model_size", sandlash_model_size() <= SANDLASH_MODEL_BYTES ? SANDLASH_STATUS_OK : SANDLASH_STATUS_INVALID,
           SANDLASH_STATUS_OK, NULL);
    expect("model_null_arrays", sandlash_model_init(model_buf, sizeof model_buf, NULL), SANDLASH_STATUS_NULL_POINTER,
           "arrays is NULL");
    expect("model_small_buffer", sandlash_model_build(model_buf, 64), SANDLASH_STATUS_BUFFER_TOO_SMALL, "model buffer has 64 bytes");
    expect("model_misaligned", sandlash_model_build((char *)model_buf + 4, sizeof model_buf - 8), SANDLASH_STATUS_MISALIGNED, NULL);
    expect("filter_before_model", sandlash_filter_init(filter_buf, sizeof filter_buf, never_initialised, SANDLASH_METHOD_MKF, x0, N, p0,
                                                       N * N), SANDLASH_STATUS_NOT_INITIALIZED, "sandlash_model_init");
    expect("model", sandlash_model_build(model_buf, sizeof model_buf), SANDLASH_STATUS_OK, NULL);
    expect("unknown_method", sandlash_filter_init(filter_buf, sizeof filter_buf, model_buf, 7, x0, N, p0, N * N),
           SANDLASH_STATUS_UNKNOWN_METHOD, "method 7");
    p0[1] = INFINITY;
    expect("non_finite_prior", sandlash_filter_init(filter_buf, sizeof filter_buf, model_buf, SANDLASH_METHOD_KF, x0, N, p0, N * N),
           SANDLASH_STATUS_NON_FINITE, "P0 has a non-finite entry at flat index 1");
    p0[1] = 0.0;
    expect("step_uninitialised", sandlash_filter_step(never_initialised, model_buf, 0.0, y, P, NULL), SANDLASH_STATUS_NOT_INITIALIZED,
           NULL);
    expect("filter", sandlash_filter_init(filter_buf, sizeof filter_buf, model_buf, SANDLASH_METHOD_MKF, x0, N, p0, N * N),
           SANDLASH_STATUS_OK, NULL);
    int updated = -1;
    expect("step_all_missing", sandlash_filter_step(filter_buf, model_buf, 1.0, y, P, &updated), SANDLASH_STATUS_OK, NULL);
    expect("not_updated", updated == 0 ? SANDLASH_STATUS_OK : SANDLASH_STATUS_INVALID, SANDLASH_STATUS_OK, NULL);
    expect("step_wrong_length", sandlash_filter_step(filter_buf, model_buf, 1.0, y, P + 1, NULL), SANDLASH_STATUS_DIMENSION,
           "y has");
    expect("step_nan_u", sandlash_filter_step(filter_buf, model_buf, NAN, y, P, NULL), SANDLASH_STATUS_NON_FINITE, "u has");
    expect("x_small", sandlash_filter_x(filter_buf, x, N - 1), SANDLASH_STATUS_BUFFER_TOO_SMALL, "out (x)");
    size_t n = 0, p = 0, k = 99;
    expect("dims", sandlash_filter_dims(filter_buf, &n, &p, &k), SANDLASH_STATUS_OK, NULL);
    expect("dims_values", (n == N && p == P && k == 1) ? SANDLASH_STATUS_OK : SANDLASH_STATUS_INVALID, SANDLASH_STATUS_OK, NULL);

    /* the tracker: d1, d2 free, m2 fixed at the model's */
    SandlashTrackConfig cfg;
    memset(&cfg, 0, sizeof cfg);
    cfg.theta0[0] = sandlash_model_d1;
    cfg.theta0[1] = sandlash_model_d2;
    cfg.theta0[2] = sandlash_model_m2;
    cfg.theta_cov0[0] = 1e-4;
    cfg.theta_cov0[4] = 1e-4;
    cfg.q_theta[0] = 1e-8;
    cfg.q_theta[1] = 1e-8;
    cfg.track_m2 = 0;
    expect("tracker", sandlash_tracker_init(filter_buf, sizeof filter_buf, model_buf, x0, N, p0, N * N, &cfg), SANDLASH_STATUS_OK, NULL);
    for (int j = 0; j < P; j++) y[j] = 0.01;
    for (int i = 0; i < 20; i++) sandlash_filter_step(filter_buf, model_buf, sin(0.1 * i), y, P, NULL);
    sandlash_real theta[3], cov[9];
    expect("tracker_theta", sandlash_tracker_theta(filter_buf, theta, cov), SANDLASH_STATUS_OK, NULL);
    expect("tracker_m2_held", theta[2] == sandlash_model_m2 && cov[8] == 0.0 && cov[0] > 0.0 ? SANDLASH_STATUS_OK
                                                                                                      : SANDLASH_STATUS_INVALID,
           SANDLASH_STATUS_OK, NULL);
    cfg.q_theta[2] = 1e-6; /* m2 fixed but given a variance */
    expect("tracker_bad_config", sandlash_tracker_init(filter_buf, sizeof filter_buf, model_buf, x0, N, p0, N * N, &cfg),
           SANDLASH_STATUS_INVALID, "tracker: ");
    return failures ? 1 : 0;
}
