//! Host numeric kernels of the inference passes that run off burn (the fused attention, the
//! pose encodings): plain loops written so that they vectorise under the caller's
//! [`pulp::Arch::dispatch`], whose target features everything here is inlined into.

/// `out = x + y`.
#[inline(always)]
pub(crate) fn add(out: &mut [f32], x: &[f32], y: &[f32]) {
    for ((o, &a), &b) in out.iter_mut().zip(x).zip(y) {
        *o = a + b;
    }
}

/// `a` (`[rows, inner]` row-major) times `b` (`[inner, n]`), into the first `rows * n` values
/// of `out`; `inner = b.len() / n` and `rows = a.len() / inner`, so `b` must hold at least one
/// row of `n` (an empty `b` or `n = 0` writes nothing). Register-blocked: an axpy per input
/// element loads and stores its output row every time and was bound by that, not by
/// arithmetic (the pose products of the fused attention ran at a fraction of this speed).
#[inline(always)]
pub(crate) fn matmul(out: &mut [f32], a: &[f32], b: &[f32], n: usize) {
    if n == 0 || b.is_empty() {
        return;
    }
    let inner = b.len() / n;
    let rows = a.len() / inner;
    let out = &mut out[..rows * n];
    let whole_rows = rows - rows % BLOCK_ROWS;
    let whole_columns = n - n % BLOCK_COLUMNS;
    // A block of rows of `a` transposed, so that the inner loop reads one short row of it per
    // row of `b` and indexes nothing it could not prove in bounds.
    let mut packed = vec![0f32; inner * BLOCK_ROWS];
    for r in (0..whole_rows).step_by(BLOCK_ROWS) {
        for (i, row) in a[r * inner..(r + BLOCK_ROWS) * inner]
            .chunks_exact(inner)
            .enumerate()
        {
            for (t, &x) in row.iter().enumerate() {
                packed[t * BLOCK_ROWS + i] = x;
            }
        }
        for c in (0..whole_columns).step_by(BLOCK_COLUMNS) {
            let mut acc = [[0f32; BLOCK_COLUMNS]; BLOCK_ROWS];
            let (a_columns, _) = packed.as_chunks::<BLOCK_ROWS>();
            for (b_row, a_column) in b.chunks_exact(n).zip(a_columns) {
                let column = &b_row.as_chunks::<BLOCK_COLUMNS>().0[c / BLOCK_COLUMNS];
                for (acc, &x) in acc.iter_mut().zip(a_column) {
                    for (o, &y) in acc.iter_mut().zip(column) {
                        *o = x.mul_add(y, *o);
                    }
                }
            }
            for (i, acc) in acc.iter().enumerate() {
                out[(r + i) * n + c..][..BLOCK_COLUMNS].copy_from_slice(acc);
            }
        }
    }
    // What the blocks leave: the last columns of the blocked rows, all columns of the rest.
    for r in 0..rows {
        let columns = if r < whole_rows { whole_columns } else { 0 };
        if columns == n {
            continue;
        }
        let row = &mut out[r * n + columns..(r + 1) * n];
        row.fill(0.0);
        for t in 0..inner {
            fused_axpy(row, a[r * inner + t], &b[t * n + columns..(t + 1) * n]);
        }
    }
}

/// Rows and columns of one register block of [`matmul`]: 6 x 16 accumulators are twelve AVX2
/// registers, leaving room for the loaded row of `b` and the broadcast element of `a` (tuned
/// on this AVX2 machine; with AVX-512 they are six registers, and a wider block would pay).
const BLOCK_ROWS: usize = 6;
const BLOCK_COLUMNS: usize = 16;

/// `out += a x`.
#[inline(always)]
pub(crate) fn axpy(out: &mut [f32], a: f32, x: &[f32]) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o += a * v;
    }
}

/// [`axpy`] as fused multiply-adds, for [`matmul`]'s rows outside its register blocks: they
/// must round exactly as the blocks do, or a row's result would depend on where in a batch it
/// falls. (Not [`axpy`] itself: where it accumulates into one row many times, as the fused
/// attention's head projections do, the longer latency of a fused multiply-add shows.)
#[inline(always)]
fn fused_axpy(out: &mut [f32], a: f32, x: &[f32]) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o = a.mul_add(v, *o);
    }
}

/// `x · y`, with lanes of partial sums so that it vectorises.
#[inline(always)]
pub(crate) fn dot(x: &[f32], y: &[f32]) -> f32 {
    dots([(x, y)])
}

/// `Σ x · y` over the pairs, accumulated in one set of lanes and reduced once (a reduction
/// costs as much as a short dot product).
#[inline(always)]
pub(crate) fn dots<const N: usize>(pairs: [(&[f32], &[f32]); N]) -> f32 {
    const LANES: usize = 16;
    let mut lanes = [0f32; LANES];
    let mut tail = 0.0;
    for (x, y) in pairs {
        let (xc, yc) = (x.chunks_exact(LANES), y.chunks_exact(LANES));
        tail += xc
            .remainder()
            .iter()
            .zip(yc.remainder())
            .map(|(a, b)| a * b)
            .sum::<f32>();
        for (a, b) in xc.zip(yc) {
            for l in 0..LANES {
                lanes[l] += a[l] * b[l];
            }
        }
    }
    // A tree of halvings, which vectorises, not a chain of scalar adds.
    let mut width = LANES / 2;
    while width > 0 {
        for l in 0..width {
            lanes[l] += lanes[l + width];
        }
        width /= 2;
    }
    lanes[0] + tail
}

/// `x = max(x, 0)`.
#[inline(always)]
pub(crate) fn relu(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

/// `(sin a, cos a)` to within a few units in the last place of f64 for `|a|` up to
/// [`SIN_COS_RANGE`] (beyond it, the standard library's): reduction by multiples of π/2 in
/// two parts (Cody and Waite), then fdlibm's kernel polynomials on `[-π/4, π/4]`. Inlined, it
/// is several times faster than libm's `sincos` call, which the pose encodings make three times
/// per pose (a twentieth of a decode step).
#[inline(always)]
pub(crate) fn sin_cos(a: f64) -> (f64, f64) {
    // π/2 as its first 33 bits and the rest: `n * PIO2_HI` is exact for |n| < 2^20.
    const PIO2_HI: f64 = 1.5707963267341256;
    const PIO2_LO: f64 = 6.077100506506192e-11;
    const S: [f64; 6] = [
        -0.16666666666666632,
        0.00833333333332249,
        -0.0001984126982985795,
        2.7557313707070068e-06,
        -2.5050760253406863e-08,
        1.58969099521155e-10,
    ];
    const C: [f64; 6] = [
        0.0416666666666666,
        -0.001388888888887411,
        2.480158728947673e-05,
        -2.7557314351390663e-07,
        2.087572321298175e-09,
        -1.1359647557788195e-11,
    ];
    if a.abs() > SIN_COS_RANGE || !a.is_finite() {
        return a.sin_cos();
    }
    let n = (a * std::f64::consts::FRAC_2_PI).round();
    let r = (a - n * PIO2_HI) - n * PIO2_LO;
    let z = r * r;
    let horner = |c: &[f64; 6]| c.iter().rev().fold(0.0_f64, |acc, &k| acc * z + k);
    let s = r + r * z * horner(&S);
    let c = 1.0 - 0.5 * z + z * z * horner(&C);
    match (n as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Largest `|a|` [`sin_cos`] reduces itself (2^19 quarter turns).
const SIN_COS_RANGE: f64 = 823_549.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_matches_the_standard_library() {
        let mut worst: f64 = 0.0;
        for i in -200_000..=200_000 {
            let a = f64::from(i) * 0.004_321 + 1e-3;
            let (s, c) = sin_cos(a);
            let (es, ec) = a.sin_cos();
            worst = worst.max((s - es).abs()).max((c - ec).abs());
        }
        for &a in &[0.0, -0.0, 1e-300, 5e5, -7.5e5, 1e7, f64::NAN, f64::INFINITY] {
            let (s, c) = sin_cos(a);
            let (es, ec) = a.sin_cos();
            assert!(
                (s - es).abs() < 1e-9 || (s.is_nan() && es.is_nan()),
                "sin {a}: {s} vs {es}"
            );
            assert!(
                (c - ec).abs() < 1e-9 || (c.is_nan() && ec.is_nan()),
                "cos {a}: {c} vs {ec}"
            );
        }
        assert!(worst < 1e-14, "worst error {worst}");
    }

    #[test]
    fn matmul_equals_the_naive_product_with_partial_blocks() {
        let (rows, inner, n) = (7, 5, 21);
        let a: Vec<f32> = (0..rows * inner).map(|i| (i % 13) as f32 - 6.0).collect();
        let b: Vec<f32> = (0..inner * n).map(|i| (i % 7) as f32 * 0.5 - 1.0).collect();
        let mut out = vec![f32::NAN; rows * n + 3];
        matmul(&mut out, &a, &b, n);
        for r in 0..rows {
            for c in 0..n {
                let expected: f32 = (0..inner).map(|t| a[r * inner + t] * b[t * n + c]).sum();
                assert!((out[r * n + c] - expected).abs() < 1e-4, "({r}, {c})");
            }
        }
        assert!(
            out[rows * n..].iter().all(|v| v.is_nan()),
            "wrote past the rows"
        );
    }

    /// A row's product is bit for bit the same whether it falls in a register block or in
    /// the rows and columns the blocks leave, so batch mates never change a row's result.
    #[test]
    fn a_row_rounds_alike_wherever_it_falls() {
        let (inner, n) = (33, 40);
        let row: Vec<f32> = (0..inner)
            .map(|t| ((t * 37) % 11) as f32 * 0.1037 - 0.5)
            .collect();
        let b: Vec<f32> = (0..inner * n)
            .map(|i| ((i * 53) % 17) as f32 * 0.0731 - 0.6)
            .collect();
        let mut alone = vec![0.0; n];
        matmul(&mut alone, &row, &b, n);
        for rows in [BLOCK_ROWS, BLOCK_ROWS + 1, 2 * BLOCK_ROWS + 3] {
            let a: Vec<f32> = (0..rows).flat_map(|_| row.iter().copied()).collect();
            let mut out = vec![0.0; rows * n];
            matmul(&mut out, &a, &b, n);
            for r in 0..rows {
                assert_eq!(out[r * n..(r + 1) * n], alone[..], "row {r} of {rows}");
            }
        }
    }
}
