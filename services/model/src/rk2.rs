//! Second-order Runge-Kutta (Heun) integration (seed eq. 9.1-9.9):
//! `k1 = f(x)`, `k2 = f(x + h·k1)`, `x ← x + h/2·(k1 + k2)`. Exact for quadratics in time,
//! stable for real eigenvalues with `h·|λ| ≤ 2`.

/// One Heun step of `x' = f(x)` for an N-dimensional state.
pub fn heun_step<const N: usize>(
    x: &[f64; N],
    h: f64,
    mut f: impl FnMut(&[f64; N]) -> [f64; N],
) -> [f64; N] {
    let k1 = f(x);
    let mut x1 = *x;
    for i in 0..N {
        x1[i] += h * k1[i];
    }
    let k2 = f(&x1);
    let mut out = *x;
    for i in 0..N {
        out[i] += 0.5 * h * (k1[i] + k2[i]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_order_accuracy_on_exponential_decay() {
        // x' = −x: Heun's local error is h³/6, so halving h divides the global error by ~4.
        let run = |h: f64| {
            let mut x = [1.0];
            let n = (1.0 / h).round() as usize;
            for _ in 0..n {
                x = heun_step(&x, h, |x| [-x[0]]);
            }
            (x[0] - (-1.0f64).exp()).abs()
        };
        let ratio = run(0.01) / run(0.005);
        assert!((ratio - 4.0).abs() < 0.1, "error ratio {ratio}");
    }
}
