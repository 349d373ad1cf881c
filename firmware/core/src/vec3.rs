//! Three-vectors as plain arrays: the equations need a handful of operations, and arrays keep
//! the board's state `Copy`, small and free of a linear-algebra dependency.

use crate::Real;

/// A three-vector.
pub type Vec3<T> = [T; 3];

#[inline(always)]
pub(crate) fn dot<T: Real>(a: Vec3<T>, b: Vec3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `S(a) b = a × b`.
#[inline(always)]
pub(crate) fn cross<T: Real>(a: Vec3<T>, b: Vec3<T>) -> Vec3<T> {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Element-wise product, i.e. `diag(a) b`.
#[inline(always)]
pub(crate) fn hadamard<T: Real>(a: Vec3<T>, b: Vec3<T>) -> Vec3<T> {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
}

#[inline(always)]
pub(crate) fn scale<T: Real>(s: T, a: Vec3<T>) -> Vec3<T> {
    [s * a[0], s * a[1], s * a[2]]
}

#[inline(always)]
pub(crate) fn add<T: Real>(a: Vec3<T>, b: Vec3<T>) -> Vec3<T> {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline(always)]
pub(crate) fn sub<T: Real>(a: Vec3<T>, b: Vec3<T>) -> Vec3<T> {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline(always)]
pub(crate) fn all_finite<T: Real>(a: &[T]) -> bool {
    a.iter().all(|x| x.is_finite())
}

#[inline(always)]
pub(crate) fn from_f32<T: Real>(a: [f32; 3]) -> Vec3<T> {
    a.map(T::from_f32)
}
