"""Spatial-algebra and rotation helpers (Warp functions, in the engine's precision, kernels.types.real).

Spatial vectors are (angular; linear): a motion vector is [ω; v_o] (v_o: velocity of the body point at the
reference point o), a force vector is [n_o; f] (n_o: moment about o). Quaternions are w, x, y, z.
"""

import warp as wp

from .types import mat33, mat63, mat66, real, vec3, vec4, vec6

ZERO = wp.constant(real(0.0))
ONE = wp.constant(real(1.0))
HALF = wp.constant(real(0.5))
TWO = wp.constant(real(2.0))


@wp.func
def sv(ang: vec3, lin: vec3) -> vec6:
    return vec6(ang[0], ang[1], ang[2], lin[0], lin[1], lin[2])


@wp.func
def ang(v: vec6) -> vec3:
    return vec3(v[0], v[1], v[2])


@wp.func
def lin(v: vec6) -> vec3:
    return vec3(v[3], v[4], v[5])


@wp.func
def cross_motion(v: vec6, m: vec6) -> vec6:
    """v ×m m: derivative of a motion vector m moving with velocity v."""
    w = ang(v)
    return sv(wp.cross(w, ang(m)), wp.cross(w, lin(m)) + wp.cross(lin(v), ang(m)))


@wp.func
def cross_force(v: vec6, f: vec6) -> vec6:
    """v ×f f: derivative of a force vector f moving with velocity v."""
    w = ang(v)
    return sv(wp.cross(w, ang(f)) + wp.cross(lin(v), lin(f)), wp.cross(w, lin(f)))


@wp.func
def skew(a: vec3) -> mat33:
    return mat33(ZERO, -a[2], a[1], a[2], ZERO, -a[0], -a[1], a[0], ZERO)


@wp.func
def block(M: mat66, r: int, c: int) -> mat33:
    """3×3 block (r, c ∈ {0, 1}) of a 6×6 matrix."""
    R = mat33()
    for i in range(3):
        for j in range(3):
            R[i, j] = M[3 * r + i, 3 * c + j]
    return R


@wp.func
def from_blocks(A: mat33, B: mat33, C: mat33, D: mat33) -> mat66:
    """[[A, B], [C, D]]."""
    M = mat66()
    for i in range(3):
        for j in range(3):
            M[i, j] = A[i, j]
            M[i, j + 3] = B[i, j]
            M[i + 3, j] = C[i, j]
            M[i + 3, j + 3] = D[i, j]
    return M


@wp.func
def spatial_inertia(mass: real, com: vec3, I_com: mat33) -> mat66:
    """Spatial inertia about o of a body with ``mass`` [kg], COM at ``com`` (relative to o) and rotational
    inertia ``I_com`` about its COM, all in world axes."""
    C = skew(com)
    mC = mass * C
    return from_blocks(I_com - mC * C, mC, -mC, mat33(mass, ZERO, ZERO, ZERO, mass, ZERO, ZERO, ZERO, mass))


@wp.func
def force_at(point: vec3, force: vec3) -> vec6:
    """Spatial force about o of ``force`` applied at ``point`` (relative to o)."""
    return sv(wp.cross(point, force), force)


@wp.func
def solve_spd66(M: mat66, b: vec6) -> vec6:
    """Solve M x = b for a symmetric positive-definite 6×6 M by 3×3 block elimination (Schur complement)."""
    A = block(M, 0, 0)
    B = block(M, 0, 1)
    D = block(M, 1, 1)
    Dinv = wp.inverse(D)
    BDinv = B * Dinv
    S = A - BDinv * wp.transpose(B)
    x = wp.inverse(S) * (ang(b) - BDinv * lin(b))
    y = Dinv * (lin(b) - wp.transpose(B) * x)
    return sv(x, y)


@wp.func
def motion_axis(axis: vec3, point: vec3) -> vec6:
    """Unit rotation about the line through ``point`` (relative to o) along ``axis``."""
    return sv(axis, wp.cross(point, axis))


@wp.func
def mat63_cols(c0: vec6, c1: vec6, c2: vec6) -> mat63:
    S = mat63()
    for r in range(6):
        S[r, 0] = c0[r]
        S[r, 1] = c1[r]
        S[r, 2] = c2[r]
    return S


# ---- rotations --------------------------------------------------------------------------------------

@wp.func
def quat_to_mat(q: vec4) -> mat33:
    """Rotation matrix of a unit w-x-y-z quaternion."""
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    return mat33(
        ONE - TWO * (y * y + z * z), TWO * (x * y - w * z), TWO * (x * z + w * y),
        TWO * (x * y + w * z), ONE - TWO * (x * x + z * z), TWO * (y * z - w * x),
        TWO * (x * z - w * y), TWO * (y * z + w * x), ONE - TWO * (x * x + y * y),
    )


@wp.func
def quat_mul(a: vec4, b: vec4) -> vec4:
    return vec4(
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    )


@wp.func
def quat_conj(q: vec4) -> vec4:
    return vec4(q[0], -q[1], -q[2], -q[3])


@wp.func
def quat_normalize(q: vec4) -> vec4:
    return q / wp.length(q)


@wp.func
def quat_from_rotvec(r: vec3) -> vec4:
    """exp of a rotation vector (axis · angle)."""
    angle = wp.length(r)
    if angle < real(1e-12):
        return quat_normalize(vec4(ONE, HALF * r[0], HALF * r[1], HALF * r[2]))
    s = wp.sin(HALF * angle) / angle
    return vec4(wp.cos(HALF * angle), s * r[0], s * r[1], s * r[2])


@wp.func
def quat_to_rotvec(q: vec4) -> vec3:
    """log of a unit quaternion as a rotation vector, angle in [0, π]."""
    w = q[0]
    v = vec3(q[1], q[2], q[3])
    if w < ZERO:
        w = -w
        v = -v
    s = wp.length(v)
    if s < real(1e-12):
        return TWO * v
    return (TWO * wp.atan2(s, w) / s) * v


@wp.func
def quat_integrate(q: vec4, omega_local: vec3, dt: real) -> vec4:
    """q ⊗ exp(ω dt) for a body-frame angular velocity (MuJoCo's mju_quatIntegrate), renormalized."""
    return quat_normalize(quat_mul(q, quat_from_rotvec(omega_local * dt)))


@wp.func
def axis_angle_mat(axis: vec3, angle: real) -> mat33:
    """Rotation matrix about a unit ``axis`` by ``angle`` [rad] (Rodrigues)."""
    K = skew(axis)
    return wp.identity(3, dtype=real) + wp.sin(angle) * K + (ONE - wp.cos(angle)) * (K * K)


@wp.func
def rot_to_quat(R: mat33) -> vec4:
    """w-x-y-z quaternion (w ≥ 0) of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    q = vec4()
    if tr > ZERO:
        s = wp.sqrt(tr + ONE) * TWO
        q = vec4(real(0.25) * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s)
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = wp.sqrt(ONE + R[0, 0] - R[1, 1] - R[2, 2]) * TWO
        q = vec4((R[2, 1] - R[1, 2]) / s, real(0.25) * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s)
    elif R[1, 1] > R[2, 2]:
        s = wp.sqrt(ONE + R[1, 1] - R[0, 0] - R[2, 2]) * TWO
        q = vec4((R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, real(0.25) * s, (R[1, 2] + R[2, 1]) / s)
    else:
        s = wp.sqrt(ONE + R[2, 2] - R[0, 0] - R[1, 1]) * TWO
        q = vec4((R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, real(0.25) * s)
    q = q / wp.length(q)
    if q[0] < ZERO:
        q = -q
    return q


@wp.func
def rot_y(angle: real) -> mat33:
    """Rotation about +Y by ``angle`` [rad]."""
    c = wp.cos(angle)
    s = wp.sin(angle)
    return mat33(c, ZERO, s, ZERO, ONE, ZERO, -s, ZERO, c)


@wp.func
def heading_of(R: mat33) -> real:
    """Heading [rad] about +Y of a body whose forward axis is +Z (0 = facing world +Z)."""
    return wp.atan2(R[0, 2], R[2, 2])


@wp.func
def wrap_angle(a: real) -> real:
    """``a`` wrapped into [−π, π) [rad]."""
    pi = real(3.141592653589793)
    return a - TWO * pi * wp.floor((a + pi) / (TWO * pi))
