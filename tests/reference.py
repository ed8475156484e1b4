"""Independent numpy reference for the sandlash test suite.

This module is a deliberately plain, second implementation of the models and
filters that the Rust core implements.  It exists only so that the tests can
compare the core against something written separately from it.  It is kept
simple on purpose -- plain Python loops over time steps, numpy only for the small
matrix algebra, ``np.linalg.inv`` for the innovation covariance -- and it must
NOT be optimised, vectorised or made clever: its value lies in being obviously
right when read side by side with the design notes.

It follows ``shared/design/paper-notes.md`` to the letter:

* section 2 -- the backlash (zones 1 rising, 2 memory, 3 falling; v(-1) = v0,
  o(-1) = o(0) so delta(0) = 0; delta = 0 may engage either side, rising tested first (changed 2026-12-16); strict thresholds);
* section 3 -- the switched pseudo-linear model A_i, B, C, eta_i;
* section 4 -- the noisy and clean simulation, in the order printed there;
* section 5 -- the modified Kalman filter ("mkf", gate Phi = 1 only when
  zone(k) == 2, exactly as printed in eq. (14)) and the same switched filter
  updated at every step ("skf");
* section 6 -- the conventional KF baseline ("kf": backlash replaced by the
  identity, A = [[A11, 0], [B22 C1, A22]], no eta, update at every step).

Beyond the paper: the simulation with backlash half-widths that change from step to
step (:func:`simulate_wear`), and the recursive pseudo-linear least squares of the
identification (:func:`recursive_pls`), both as the plain loops the package ran before
the core took them over.

Missing measurements: a NaN entry of y(k) means that component is missing; only
the observed components are used, and a step with no observed component gets no
measurement update, whatever the method.

Only numpy is used.
"""

import numpy as np

RISING = 1
MEMORY = 2
FALLING = 3


# ---------------------------------------------------------------------------
# Section 2: the backlash
# ---------------------------------------------------------------------------

def backlash_step(o, o_prev, v_prev, m1, m2, d1, d2):
    """One step of the backlash (paper-notes section 2).  Returns (v, zone)."""
    delta = o - o_prev
    if o > v_prev / m1 + d1 and delta >= 0:
        return m1 * (o - d1), RISING
    if o < v_prev / m2 - d2 and delta <= 0:
        return m2 * (o + d2), FALLING
    return v_prev, MEMORY


def backlash_play(o, v_prev, m1, m2, d1, d2):
    """The play operator: v_prev clamped to the band [m1 (o - d1), m2 (o + d2)],
    the lower line winning where the lines cross.  No direction of motion: what the
    unscented filter's sigma points run (continuous in o and v_prev)."""
    return max(m1 * (o - d1), min(m2 * (o + d2), v_prev))


def backlash(o, m1, m2, d1, d2, v0=0.0):
    """Run the backlash over a 1-D input sequence o.

    Returns (v, zone): v float array, zone int array (1 rising, 2 memory,
    3 falling).  Memory starts as v(-1) = v0 and o(-1) = o(0).
    """
    o = np.asarray(o, dtype=float)
    N = len(o)
    v = np.zeros(N)
    zone = np.zeros(N, dtype=int)
    v_prev = float(v0)
    o_prev = o[0] if N > 0 else 0.0
    for k in range(N):
        v[k], zone[k] = backlash_step(o[k], o_prev, v_prev, m1, m2, d1, d2)
        v_prev = v[k]
        o_prev = o[k]
    return v, zone


# ---------------------------------------------------------------------------
# Section 3 and 6: the matrices
# ---------------------------------------------------------------------------

def _blocks(A11, B11, C1, A22, B22, C2):
    """Convert the block arguments to float arrays of the documented shapes."""
    A11 = np.atleast_2d(np.asarray(A11, dtype=float))
    B11 = np.asarray(B11, dtype=float).reshape(-1)
    C1 = np.asarray(C1, dtype=float).reshape(-1)
    A22 = np.atleast_2d(np.asarray(A22, dtype=float))
    B22 = np.asarray(B22, dtype=float).reshape(-1)
    C2 = np.atleast_2d(np.asarray(C2, dtype=float))
    return A11, B11, C1, A22, B22, C2


def switched_matrices(A11, B11, C1, A22, B22, C2, m1, m2, d1, d2, Cy1=None):
    """The switched pseudo-linear model (section 3) and the KF matrix (section 6).

    Cy1 (p1, n1), optional: measured rows over x1 (a motor encoder), listed before
    the rows of C2 (beyond the paper, which has none).

    Returns a dict with
      A1, A2, A3 : (n, n)  A_i = [[A11, 0], [A21_i, A22]]
      B          : (n,)    [B11; 0]
      C          : (p, n)  [[Cy1, 0], [0, C2]] ([0, C2] without Cy1)
      eta1       : (n,)    [0; -m1 d1 B22]
      eta2       : (n,)    [0; B22], the vector that multiplies v(k-1)
      eta3       : (n,)    [0; m2 d2 B22]
      A_kf       : (n, n)  [[A11, 0], [B22 C1, A22]]
    """
    A11, B11, C1, A22, B22, C2 = _blocks(A11, B11, C1, A22, B22, C2)
    n1 = A11.shape[0]
    n2 = A22.shape[0]
    n = n1 + n2
    Cy1 = np.zeros((0, n1)) if Cy1 is None else np.atleast_2d(np.asarray(Cy1, dtype=float))
    p1 = Cy1.shape[0]
    p = p1 + C2.shape[0]

    B22C1 = np.outer(B22, C1)  # (n2, n1)

    def make_A(A21):
        A = np.zeros((n, n))
        A[:n1, :n1] = A11
        A[n1:, :n1] = A21
        A[n1:, n1:] = A22
        return A

    A1 = make_A(m1 * B22C1)
    A2 = make_A(np.zeros((n2, n1)))
    A3 = make_A(m2 * B22C1)
    A_kf = make_A(B22C1)

    B = np.zeros(n)
    B[:n1] = B11

    C = np.zeros((p, n))
    C[:p1, :n1] = Cy1
    C[p1:, n1:] = C2

    eta1 = np.zeros(n)
    eta1[n1:] = -m1 * d1 * B22
    eta2 = np.zeros(n)
    eta2[n1:] = B22
    eta3 = np.zeros(n)
    eta3[n1:] = m2 * d2 * B22

    return {
        "A1": A1, "A2": A2, "A3": A3,
        "B": B, "C": C,
        "eta1": eta1, "eta2": eta2, "eta3": eta3,
        "A_kf": A_kf,
    }


# ---------------------------------------------------------------------------
# Section 4: simulation
# ---------------------------------------------------------------------------

def _simulate_once(A11, B11, C1, A22, B22, C2, m1, m2, d1, d2, v0, u, x0, w, r, Cy1, offset):
    """The recursion of section 4, in the order printed there (with the L1-side rows
    Cy1 x1 before C2 x2 and the offset added, beyond the paper)."""
    n1 = A11.shape[0]
    n2 = A22.shape[0]
    n = n1 + n2
    p = Cy1.shape[0] + C2.shape[0]
    N = len(u)

    x = np.zeros((N, n))
    y = np.zeros((N, p))
    o = np.zeros(N)
    v = np.zeros(N)
    zone = np.zeros(N, dtype=int)

    x1 = x0[:n1].copy()
    x2 = x0[n1:].copy()
    v_prev = float(v0)
    o_prev = None
    for k in range(N):
        x[k, :n1] = x1
        x[k, n1:] = x2
        o[k] = C1 @ x1
        if o_prev is None:
            o_prev = o[k]  # o(-1) = o(0)
        v[k], zone[k] = backlash_step(o[k], o_prev, v_prev, m1, m2, d1, d2)
        y[k] = np.concatenate([Cy1 @ x1, C2 @ x2]) + offset + r[k]
        x1_next = A11 @ x1 + B11 * u[k] + w[k, :n1]
        x2_next = A22 @ x2 + B22 * v[k] + w[k, n1:]
        x1, x2 = x1_next, x2_next
        v_prev = v[k]
        o_prev = o[k]
    return x, y, o, v, zone


def simulate(A11, B11, C1, A22, B22, C2, m1, m2, d1, d2, v0, u, x0, w, r, Cy1=None, offset=None):
    """Simulate the noisy sandwich system and its clean twin (section 4).

    u (N,), x0 (n,), w (N, n) process noise, r (N, p) measurement noise; Cy1 (p1, n1)
    and offset (p,) optional, as in :func:`kalman`.
    Returns a dict with x (N, n) = x(0..N-1), y (N, p), x_clean, y_clean (same
    recursion with w = r = 0, same u and x0), and o, v, zone (N,) of the noisy
    system.
    """
    A11, B11, C1, A22, B22, C2 = _blocks(A11, B11, C1, A22, B22, C2)
    n = A11.shape[0] + A22.shape[0]
    Cy1 = np.zeros((0, A11.shape[0])) if Cy1 is None else np.atleast_2d(np.asarray(Cy1, dtype=float))
    p = Cy1.shape[0] + C2.shape[0]
    offset = np.zeros(p) if offset is None else np.asarray(offset, dtype=float).reshape(p)
    u = np.asarray(u, dtype=float).reshape(-1)
    N = len(u)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    w = np.asarray(w, dtype=float).reshape(N, n)
    r = np.asarray(r, dtype=float).reshape(N, p)

    x, y, o, v, zone = _simulate_once(
        A11, B11, C1, A22, B22, C2, m1, m2, d1, d2, v0, u, x0, w, r, Cy1, offset)
    x_clean, y_clean, _, _, _ = _simulate_once(
        A11, B11, C1, A22, B22, C2, m1, m2, d1, d2, v0, u, x0,
        np.zeros((N, n)), np.zeros((N, p)), Cy1, offset)

    return {
        "x": x, "y": y,
        "x_clean": x_clean, "y_clean": y_clean,
        "o": o, "v": v, "zone": zone,
    }


# ---------------------------------------------------------------------------
# Sections 5 and 6: the filters
# ---------------------------------------------------------------------------

def kalman(A11, B11, C1, A22, B22, C2, m1, m2, d1, d2, v0, Q, R, u, y, x0, P0,
           method, Cy1=None, offset=None):
    """Run the "mkf", "skf" or "kf" filter (sections 5 and 6).

    Beyond the paper: Cy1 (p1, n1), measured rows over x1 listed first, and offset
    (p,), a constant added to each output: y = [Cy1 x1; C2 x2] + offset + r, so the
    innovation is y - C x̂(k|k-1) - offset.

    u (N,), y (N, p) with NaN for missing components, x0 (n,) prior x̂(0),
    P0 (n, n), Q (n, n), R (p, p).  Returns a dict with
      x (N, n), P (N, n, n)          posterior estimate and covariance, x[0] = x0
      zone (N,) int                  estimated backlash zone (0 for "kf")
      v (N,)                         v̂(k) (ô(k) = C1 x̂1(k) for "kf")
      updated (N,) bool              measurement update applied at step k
      innovation (N, p)              y(k) - C x̂(k|k-1), NaN where not updated
                                     or where the component was missing
      innovation_cov (N, p, p)       C P(k|k-1) C' + R, same NaN rule
    """
    if method not in ("mkf", "skf", "kf"):
        raise ValueError("method must be 'mkf', 'skf' or 'kf', got %r" % (method,))

    A11, B11, C1, A22, B22, C2 = _blocks(A11, B11, C1, A22, B22, C2)
    n1 = A11.shape[0]
    n = n1 + A22.shape[0]
    p1 = 0 if Cy1 is None else np.atleast_2d(Cy1).shape[0]
    p = p1 + C2.shape[0]
    offset = np.zeros(p) if offset is None else np.asarray(offset, dtype=float).reshape(p)
    u = np.asarray(u, dtype=float).reshape(-1)
    N = len(u)
    y = np.asarray(y, dtype=float).reshape(N, p)
    Q = np.asarray(Q, dtype=float).reshape(n, n)
    R = np.asarray(R, dtype=float).reshape(p, p)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    P0 = np.asarray(P0, dtype=float).reshape(n, n)

    mats = switched_matrices(A11, B11, C1, A22, B22, C2, m1, m2, d1, d2, Cy1)
    B = mats["B"]
    C = mats["C"]
    I = np.eye(n)

    x_out = np.zeros((N, n))
    P_out = np.zeros((N, n, n))
    zone_out = np.zeros(N, dtype=int)
    v_out = np.zeros(N)
    updated = np.zeros(N, dtype=bool)
    innovation = np.full((N, p), np.nan)
    innovation_cov = np.full((N, p, p), np.nan)

    # Step 0: the prior, and the estimated backlash on ô(0) with
    # ô(-1) = ô(0) and v̂(-1) = v0.
    x_hat = x0.copy()
    P = P0.copy()
    o_hat = C1 @ x_hat[:n1]
    if method == "kf":
        zone_k, v_k = 0, o_hat
    else:
        v_k, zone_k = backlash_step(o_hat, o_hat, float(v0), m1, m2, d1, d2)
    x_out[0] = x_hat
    P_out[0] = P
    zone_out[0] = zone_k
    v_out[0] = v_k
    o_prev = o_hat
    v_prev = v_k

    for k in range(N - 1):
        # --- predict with the model of zone(k) ---
        if method == "kf":
            A = mats["A_kf"]
            eta = np.zeros(n)
        elif zone_out[k] == RISING:
            A = mats["A1"]
            eta = mats["eta1"]
        elif zone_out[k] == MEMORY:
            A = mats["A2"]
            # eta_2 = [0; B22] v̂(k-1); in zone 2 v̂(k) = v̂(k-1).
            eta = mats["eta2"] * v_out[k]
        else:
            A = mats["A3"]
            eta = mats["eta3"]
        x_pred = A @ x_hat + B * u[k] + eta
        P_pred = A @ P @ A.T + Q

        # --- gate ---
        if method == "mkf":
            phi = zone_out[k] == MEMORY
        else:
            phi = True
        observed = [j for j in range(p) if not np.isnan(y[k + 1, j])]
        if len(observed) == 0:
            phi = False

        # --- update (Joseph form) ---
        if phi:
            C_o = C[observed, :]
            R_oo = R[np.ix_(observed, observed)]
            y_o = y[k + 1, observed]
            S = C_o @ P_pred @ C_o.T + R_oo
            K = P_pred @ C_o.T @ np.linalg.inv(S)
            e = y_o - offset[observed] - C_o @ x_pred
            x_hat = x_pred + K @ e
            IKC = I - K @ C_o
            P = IKC @ P_pred @ IKC.T + K @ R_oo @ K.T
            updated[k + 1] = True
            for a, ja in enumerate(observed):
                innovation[k + 1, ja] = e[a]
                for b, jb in enumerate(observed):
                    innovation_cov[k + 1, ja, jb] = S[a, b]
        else:
            x_hat = x_pred
            P = P_pred

        # --- estimated backlash at k+1 ---
        o_hat = C1 @ x_hat[:n1]
        if method == "kf":
            zone_k, v_k = 0, o_hat
        else:
            v_k, zone_k = backlash_step(o_hat, o_prev, v_prev, m1, m2, d1, d2)

        x_out[k + 1] = x_hat
        P_out[k + 1] = P
        zone_out[k + 1] = zone_k
        v_out[k + 1] = v_k
        o_prev = o_hat
        v_prev = v_k

    return {
        "x": x_out,
        "P": P_out,
        "zone": zone_out,
        "v": v_out,
        "updated": updated,
        "innovation": innovation,
        "innovation_cov": innovation_cov,
    }


# ---------------------------------------------------------------------------
# Section 4 with a wearing backlash: half-widths d1[k], d2[k] per step
# ---------------------------------------------------------------------------

def simulate_wear(A11, B11, C1, A22, B22, C2, m1, m2, d1, d2, v0, u, x0, w, r):
    """Simulate the noisy system and its clean twin with the backlash half-widths
    d1[k], d2[k] of step k (arrays of N; m1, m2, v0 fixed), in the order of section 4.

    The plain loop that ``sandlash.simulate_wear`` ran in Python before the core took
    it over.  Returns a dict with x, y, x_clean, y_clean, o, v, zone as
    :func:`simulate` does.
    """
    A11, B11, C1, A22, B22, C2 = _blocks(A11, B11, C1, A22, B22, C2)
    n1 = A11.shape[0]
    n = n1 + A22.shape[0]
    p = C2.shape[0]
    u = np.asarray(u, dtype=float).reshape(-1)
    N = len(u)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    d1 = np.asarray(d1, dtype=float).reshape(N)
    d2 = np.asarray(d2, dtype=float).reshape(N)

    def run(noise_w, noise_r):
        x = np.empty((N, n))
        y = np.empty((N, p))
        o = np.empty(N)
        v = np.empty(N)
        zone = np.empty(N, dtype=int)
        xk = x0.copy()
        o_prev, v_prev = None, float(v0)
        for k in range(N):
            x[k] = xk
            x1, x2 = xk[:n1], xk[n1:]
            ok = float(C1 @ x1)
            if o_prev is None:
                o_prev = ok  # o(-1) = o(0): delta(0) = 0
            # the backlash of section 2 with d1[k], d2[k]
            vk, zk = backlash_step(ok, o_prev, v_prev, m1, m2, d1[k], d2[k])
            o[k], v[k], zone[k] = ok, vk, zk
            y[k] = C2 @ x2 + noise_r[k]
            xk = np.concatenate([A11 @ x1 + B11 * u[k], A22 @ x2 + B22 * vk]) + noise_w[k]
            o_prev, v_prev = ok, vk
        return x, y, o, v, zone

    w = np.asarray(w, dtype=float).reshape(N, n)
    r = np.asarray(r, dtype=float).reshape(N, p)
    x, y, o, v, zone = run(w, r)
    x_clean, y_clean, _, _, _ = run(np.zeros((N, n)), np.zeros((N, p)))
    return {"x": x, "y": y, "x_clean": x_clean, "y_clean": y_clean, "o": o, "v": v, "zone": zone}


# ---------------------------------------------------------------------------
# Identification: recursive pseudo-linear least squares
# ---------------------------------------------------------------------------

def _markov(alpha, beta):
    """B of an observer-form block: B[i] = beta[i] + sum_{j<i} alpha[j] B[i-1-j]."""
    n = len(alpha)
    B = np.zeros(n)
    for i in range(n):
        B[i] = beta[i] + sum(alpha[j] * B[i - 1 - j] for j in range(i))
    return B


def _difference(A_last, B):
    """(alpha, beta) of an observer-form block with last row A_last and input B."""
    n = len(A_last)
    alpha = np.asarray(A_last, dtype=float)[::-1].copy()
    beta = np.zeros(n)
    for i in range(n):
        beta[i] = B[i] - sum(alpha[j] * B[i - 1 - j] for j in range(i))
    return alpha, beta


def _theta_to_regression(n1, n2, theta):
    """theta = [A11 last row, B11, d1, m2, d2, A22 last row, B22[1:]] ->
    p = [a2, b2[1:], a1, b1, d1, m2 - 1, m2 d2]."""
    theta = np.asarray(theta, dtype=float)
    a1, b1 = _difference(theta[:n1], theta[n1:2 * n1])
    d1, m2, d2 = theta[2 * n1:2 * n1 + 3]
    B22 = np.concatenate([[1.0], theta[2 * n1 + 3 + n2:]])
    a2, b2 = _difference(theta[2 * n1 + 3:2 * n1 + 3 + n2], B22)
    return np.concatenate([a2, b2[1:], a1, b1, [d1, m2 - 1.0, m2 * d2]])


def _regression_to_theta(n1, n2, p):
    """The inverse of :func:`_theta_to_regression` (d2 = 0 where m2 <= 0)."""
    a2, b2 = p[:n2], np.concatenate([[1.0], p[n2:2 * n2 - 1]])
    a1, b1 = p[2 * n2 - 1:2 * n2 - 1 + n1], p[2 * n2 - 1 + n1:2 * n2 - 1 + 2 * n1]
    d1, m2m1, m2d2 = p[-3:]
    m2 = 1.0 + m2m1
    d2 = m2d2 / m2 if m2 > 0 else 0.0
    return np.concatenate([a1[::-1], _markov(a1, b1), [d1, m2, d2], a2[::-1], _markov(a2, b2)[1:]])


def recursive_pls(n1, n2, u, y, theta0, passes=6, p0=1.0, forgetting=0.999, m2_min=0.05):
    """Recursive pseudo-linear least squares with key-term separation (the loop that
    ``sandlash.identify.recursive_pls`` ran in Python before the core took it over).

    u (N,), y (N,) with NaN for missing samples, theta0 the starting parameters in the
    order [A11 last row, B11, d1, m2, d2, A22 last row, B22[1:]].  Returns (theta,
    history, residual_rms): the final parameters, the parameters after every update of
    every pass ((passes * N, size), NaN where no update was made) and the RMS of the
    a-priori residuals of each pass.
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1)
    N = len(u)
    p = _theta_to_regression(n1, n2, theta0)
    size = p.shape[0]
    i_a1 = 2 * n2 - 1
    i_b1 = i_a1 + n1
    i_d1 = size - 3
    start = max(n2, n1 + 1) + 1
    history = np.full((passes * N, size), np.nan)
    rms = np.empty(passes)
    y_ok = np.isfinite(y)
    P = p0 * np.eye(size)
    for ps in range(passes):
        o = np.zeros(N)
        v = np.zeros(N)
        zone = np.full(N, 2, dtype=np.int8)
        sq, count = 0.0, 0
        phi = np.empty(size)
        for k in range(1, N):
            # o(k-1) and the backlash at k-1 from the latest parameters.
            j = k - 1
            oj = 0.0
            for i in range(1, n1 + 1):
                if j - i >= 0:
                    oj += p[i_a1 + i - 1] * o[j - i] + p[i_b1 + i - 1] * u[j - i]
            o[j] = oj
            d1 = max(p[i_d1], 0.0)
            m2 = max(1.0 + p[i_d1 + 1], m2_min)
            d2 = max(p[i_d1 + 2], 0.0) / m2
            vprev = v[j - 1] if j >= 1 else 0.0
            oprev = o[j - 1] if j >= 1 else oj
            delta = oj - oprev
            if oj > vprev + d1 and delta >= 0:
                zone[j], v[j] = 1, oj - d1
            elif oj < vprev / m2 - d2 and delta <= 0:
                zone[j], v[j] = 3, m2 * (oj + d2)
            else:
                zone[j], v[j] = 2, vprev
            if k < start or not y_ok[k] or not np.all(y_ok[k - n2:k]):
                continue
            f1, f2, f3 = float(zone[j] == 1), float(zone[j] == 2), float(zone[j] == 3)
            phi[:n2] = y[k - n2:k][::-1]
            for i in range(2, n2 + 1):
                phi[n2 + i - 2] = v[k - i]
            for i in range(1, n1 + 1):
                phi[i_a1 + i - 1] = f1 * o[j - i]
                phi[i_b1 + i - 1] = f1 * u[j - i]
            phi[i_d1] = -f1
            phi[i_d1 + 1] = f3 * oj
            phi[i_d1 + 2] = f3
            target = y[k] - f2 * vprev - f3 * oj
            e = target - phi @ p
            Pphi = P @ phi
            denom = forgetting + phi @ Pphi
            gain = Pphi / denom
            p = p + gain * e
            P = (P - np.outer(gain, Pphi)) / forgetting
            P = 0.5 * (P + P.T)
            p[i_d1] = max(p[i_d1], 0.0)
            p[i_d1 + 1] = max(p[i_d1 + 1], m2_min - 1.0)
            p[i_d1 + 2] = max(p[i_d1 + 2], 0.0)
            sq += e * e
            count += 1
            history[ps * N + k] = _regression_to_theta(n1, n2, p)
        rms[ps] = np.sqrt(sq / max(count, 1))
    return _regression_to_theta(n1, n2, p), history, rms
