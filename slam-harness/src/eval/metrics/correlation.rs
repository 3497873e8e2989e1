//! Pearson, Spearman and Kendall correlation with two-sided p-values.
//!
//! Pearson r with p from Student's t = r √((n − 2)/(1 − r²)), n − 2 degrees of freedom;
//! Spearman ρ = Pearson r of the (average) ranks, same p; Kendall τ-b with the normal
//! approximation of the tie-corrected variance of S = C − D (Kendall, *Rank Correlation
//! Methods*, 1970): `scipy.stats`' asymptotic tests, whose values the tests reproduce. The t distribution's CDF uses the regularised incomplete
//! beta function by Lentz's continued fraction (Numerical Recipes, 3rd ed., §6.4).

use serde::Serialize;

/// A coefficient and its two-sided p-value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Correlation {
    /// The coefficient.
    pub value: f64,
    /// Two-sided p-value.
    pub p_value: f64,
}

fn ln_gamma(x: f64) -> f64 {
    // Lanczos, g = 7, n = 9.
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let tiny = 1e-300;
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..300 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < tiny { tiny } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < tiny { tiny } else { c };
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < tiny { tiny } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < tiny { tiny } else { c };
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// Regularised incomplete beta I_x(a, b).
pub fn inc_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let bt = (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        bt * beta_cf(a, b, x) / a
    } else {
        1.0 - bt * beta_cf(b, a, 1.0 - x) / b
    }
}

/// Two-sided p-value of Student's t with `df` degrees of freedom.
pub fn t_two_sided_p(t: f64, df: f64) -> f64 {
    inc_beta(0.5 * df, 0.5, df / (df + t * t))
}

fn normal_two_sided_p(z: f64) -> f64 {
    libm::erfc(z.abs() / std::f64::consts::SQRT_2)
}

/// Pearson's r.
pub fn pearson(x: &[f64], y: &[f64]) -> Correlation {
    let n = x.len().min(y.len());
    let (mx, my) = (
        x.iter().take(n).sum::<f64>() / n as f64,
        y.iter().take(n).sum::<f64>() / n as f64,
    );
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        sxy += (x[i] - mx) * (y[i] - my);
        sxx += (x[i] - mx).powi(2);
        syy += (y[i] - my).powi(2);
    }
    let r = (sxy / (sxx * syy).sqrt()).clamp(-1.0, 1.0);
    let df = n as f64 - 2.0;
    let p = if r.abs() >= 1.0 || df <= 0.0 {
        0.0
    } else {
        t_two_sided_p(r * (df / (1.0 - r * r)).sqrt(), df)
    };
    Correlation {
        value: r,
        p_value: p,
    }
}

fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let avg = 0.5 * (i + j) as f64 + 1.0;
        for k in i..=j {
            r[idx[k]] = avg;
        }
        i = j + 1;
    }
    r
}

/// Spearman's ρ.
pub fn spearman(x: &[f64], y: &[f64]) -> Correlation {
    pearson(&ranks(x), &ranks(y))
}

/// Sizes of the groups of equal values.
fn tie_groups(x: &[f64]) -> Vec<f64> {
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    let mut out = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[i] {
            j += 1;
        }
        if j > i {
            out.push((j - i + 1) as f64);
        }
        i = j + 1;
    }
    out
}

/// Kendall's τ-b, p-value from the tie-corrected variance of S = C − D.
pub fn kendall(x: &[f64], y: &[f64]) -> Correlation {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let (mut concordant, mut discordant, mut tx, mut ty) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for i in 0..n {
        for j in i + 1..n {
            let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
            if dx == 0.0 && dy == 0.0 {
                continue;
            } else if dx == 0.0 {
                tx += 1.0;
            } else if dy == 0.0 {
                ty += 1.0;
            } else if dx * dy > 0.0 {
                concordant += 1.0;
            } else {
                discordant += 1.0;
            }
        }
    }
    let tau = (concordant - discordant)
        / ((concordant + discordant + tx) * (concordant + discordant + ty)).sqrt();
    let nf = n as f64;
    let (gx, gy) = (tie_groups(x), tie_groups(y));
    let sum = |g: &[f64], f: &dyn Fn(f64) -> f64| g.iter().map(|&t| f(t)).sum::<f64>();
    let v0 = nf * (nf - 1.0) * (2.0 * nf + 5.0);
    let vt = sum(&gx, &|t| t * (t - 1.0) * (2.0 * t + 5.0));
    let vu = sum(&gy, &|t| t * (t - 1.0) * (2.0 * t + 5.0));
    let v1 = sum(&gx, &|t| t * (t - 1.0)) * sum(&gy, &|t| t * (t - 1.0)) / (2.0 * nf * (nf - 1.0));
    let v2 = sum(&gx, &|t| t * (t - 1.0) * (t - 2.0)) * sum(&gy, &|t| t * (t - 1.0) * (t - 2.0))
        / (9.0 * nf * (nf - 1.0) * (nf - 2.0));
    let var = (v0 - vt - vu) / 18.0 + v1 + v2;
    Correlation {
        value: tau,
        p_value: normal_two_sided_p((concordant - discordant) / var.sqrt()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_and_p_values_match_scipy() {
        // Expected values printed by scipy 1.17.1: stats.pearsonr, stats.spearmanr,
        // stats.kendalltau(method="asymptotic").
        let close = |c: Correlation, v: f64, p: f64| {
            (c.value - v).abs() < 1e-9 && (c.p_value - p).abs() < 1e-6 * p.max(1e-3)
        };
        let x = [0.5, 1.2, 1.9, 3.3, 4.1, 5.0, 6.2, 7.7];
        let y = [10.1, 9.7, 12.4, 11.0, 15.3, 14.2, 18.9, 17.5];
        assert!(
            close(
                pearson(&x, &y),
                0.905_594_688_566_761_6,
                0.001_957_316_312_441_097_5
            ),
            "{:?}",
            pearson(&x, &y)
        );
        assert!(
            close(
                spearman(&x, &y),
                0.904_761_904_761_904_8,
                0.002_008_275_505_429_469
            ),
            "{:?}",
            spearman(&x, &y)
        );
        assert!(
            close(
                kendall(&x, &y),
                0.714_285_714_285_714_2,
                0.013_347_575_926_843_162
            ),
            "{:?}",
            kendall(&x, &y)
        );
        // With ties.
        let (a, b) = (
            [1.0, 2.0, 2.0, 3.0, 4.0, 5.0],
            [2.0, 3.0, 3.0, 5.0, 4.0, 6.0],
        );
        assert!(
            close(
                spearman(&a, &b),
                0.941_176_470_588_235_4,
                0.005_088_540_606_554_023
            ),
            "{:?}",
            spearman(&a, &b)
        );
        assert!(
            close(
                kendall(&a, &b),
                0.857_142_857_142_857_2,
                0.019_517_481_182_177_75
            ),
            "{:?}",
            kendall(&a, &b)
        );
    }

    #[test]
    fn t_distribution_p_values() {
        // scipy: 2 · stats.t.sf(2.22813885, 10) = 0.0500000002; stats.beta.cdf(0.4, 2, 3) = 0.5248.
        assert!((t_two_sided_p(2.228_138_85, 10.0) - 0.050_000_000_2).abs() < 1e-9);
        assert!((inc_beta(2.0, 3.0, 0.4) - 0.5248).abs() < 1e-12);
    }
}
