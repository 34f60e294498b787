//! The core's loosely typed entry points: parameters and config fields set by name, counts,
//! the stepper, snapshot bytes, and LQR/DLQR on small matrices. Each refuses bad input with
//! `Err` and never panics; what it accepts is what its checks promise.

#![no_main]

mod common;

use arbitrary::{Result, Unstructured};
use common::{num, with_checksum};
use krang_env::control::{dlqr, lqr};
use krang_env::env::batch::{AutoresetMode, Batch};
use krang_env::env::config::{positive_count, EnvConfig, ParamRange};
use krang_env::integrate::{Stepper, MAX_SUBSTEPS_PER_STEP};
use krang_env::params::KrangParams;
use libfuzzer_sys::fuzz_target;
use nalgebra::DMatrix;

fuzz_target!(|data: &[u8]| {
    let mut u = Unstructured::new(data);
    let _ = match u.int_in_range(0u8..=4) {
        Ok(0) => params_by_name(&mut u),
        Ok(1) => config_ranges(&mut u),
        Ok(2) => counts_and_stepper(&mut u),
        Ok(3) => restore_bytes(&mut u),
        _ => riccati(&mut u),
    };
});

/// A field name, a known one changed a little, or any string.
fn name(u: &mut Unstructured<'_>) -> Result<String> {
    let names: Vec<&str> = KrangParams::field_names().collect();
    Ok(match u.int_in_range(0u8..=3)? {
        0 | 1 => u.choose(&names)?.to_string(),
        2 => {
            let mut s = u.choose(&names)?.to_string();
            match u.int_in_range(0u8..=2)? {
                0 => s = s.to_uppercase(),
                1 => s.push(u.arbitrary()?),
                _ => {
                    s.pop();
                }
            }
            s
        }
        _ => String::from(u.arbitrary::<&str>()?),
    })
}

fn params_by_name(u: &mut Unstructured<'_>) -> Result<()> {
    let mut p = KrangParams::default();
    for _ in 0..u.int_in_range(0..=16)? {
        let name = name(u)?;
        let known = KrangParams::field_names().any(|n| n == name);
        let value = num(u, 1.0)?;
        assert_eq!(p.set(&name, value).is_ok(), known, "set {name:?}");
        assert_eq!(KrangParams::field_range(&name).is_ok(), known);
        if known {
            assert_eq!(p.get(&name).unwrap().to_bits(), value.to_bits(), "{name} round trips");
        } else {
            assert!(p.get(&name).is_err());
        }
    }
    // validate() accepts exactly the plants with every field in its range.
    let in_ranges = KrangParams::field_names().all(|name| {
        let (low, high) = KrangParams::field_range(name).unwrap();
        (low..=high).contains(&p.get(name).unwrap())
    });
    assert_eq!(p.validate().is_ok(), in_ranges, "{p:?}");
    Ok(())
}

fn config_ranges(u: &mut Unstructured<'_>) -> Result<()> {
    let mut config = EnvConfig::default();
    for _ in 0..u.int_in_range(0..=4)? {
        config.param_ranges.push(ParamRange { field: name(u)?, low: num(u, 0.9)?, high: num(u, 1.1)? });
    }
    for _ in 0..u.int_in_range(0..=3)? {
        let name = name(u)?;
        let _ = config.params.set(&name, num(u, 1.0)?);
    }
    if config.validate().is_ok() {
        for range in &config.param_ranges {
            let nominal = config.params.get(&range.field).expect("a validated range names a field");
            let (low, high) = KrangParams::field_range(&range.field).unwrap();
            assert!(0.0 < range.low && range.low <= range.high, "{range:?}");
            assert!(low <= nominal * range.low && nominal * range.high <= high, "{range:?}");
        }
    }
    Ok(())
}

fn counts_and_stepper(u: &mut Unstructured<'_>) -> Result<()> {
    let value: i64 = u.arbitrary()?;
    match positive_count("count", value) {
        Ok(c) => assert!(value >= 1 && c == value as u64),
        Err(_) => assert!(value < 1),
    }
    let (period, substep) = (num(u, 0.002)?, num(u, 0.001)?);
    if let Ok(stepper) = Stepper::new(period, substep) {
        assert!(period.is_finite() && period > 0.0 && substep > 0.0);
        let substeps = stepper.substeps_per_period();
        assert!((1..=MAX_SUBSTEPS_PER_STEP).contains(&substeps), "{stepper:?}: {substeps}");
    }
    Ok(())
}

fn restore_bytes(u: &mut Unstructured<'_>) -> Result<()> {
    let n = u.int_in_range(1..=3usize)?;
    let mut batch = Batch::new(EnvConfig::default(), n, AutoresetMode::NextStep, 1).expect("default config");
    let good = batch.snapshot();
    let raw: &[u8] = u.arbitrary()?;
    let bytes = match u.int_in_range(0u8..=2)? {
        // Anything at all.
        0 => raw.to_vec(),
        // A valid header (magic, version, count) before arbitrary records, checksum redone.
        1 => with_checksum(good[..20].iter().chain(raw).copied().collect()),
        // The batch's own snapshot overwritten from some offset on, checksum redone.
        _ => {
            let mut body = good[..good.len() - 8].to_vec();
            let at = u.choose_index(body.len())?;
            for (b, r) in body[at..].iter_mut().zip(raw) {
                *b = *r;
            }
            with_checksum(body)
        }
    };
    match batch.restore(&bytes) {
        Ok(()) => {
            // Whatever it accepted must step to finite outputs.
            let mut out = krang_env::env::batch::StepArrays::zeros(n);
            batch.step(&vec![0.0; n], out.outputs()).expect("a restored batch steps");
            assert!(out.observation.iter().all(|v| v.is_finite()), "{:?}", out.observation);
            let floats = out.reward.iter().chain(&out.state).chain(&out.current).chain(&out.force).chain(&out.time);
            assert!(floats.clone().all(|v| v.is_finite()), "{out:?}");
        }
        Err(_) => assert_eq!(batch.snapshot(), good, "a refused snapshot changed the batch"),
    }
    Ok(())
}

fn matrix(u: &mut Unstructured<'_>, rows: usize, cols: usize, diagonal: f64) -> Result<DMatrix<f64>> {
    let mut m = DMatrix::zeros(rows, cols);
    for i in 0..rows {
        for j in 0..cols {
            let nominal = if i == j { diagonal } else { 0.5 };
            m[(i, j)] = if u.ratio(1, 3)? { 0.0 } else { num(u, nominal)? };
        }
    }
    Ok(m)
}

fn riccati(u: &mut Unstructured<'_>) -> Result<()> {
    let n = u.int_in_range(1..=3usize)?;
    let m = u.int_in_range(1..=2usize)?;
    let a = matrix(u, n, n, 1.0)?;
    let b = matrix(u, n, m, 1.0)?;
    let mut q = matrix(u, n, n, 1.0)?;
    let mut r = matrix(u, m, m, 1.0)?;
    if u.ratio(3, 4)? {
        // Mostly symmetric weights, so that the solvers run rather than the checks refusing.
        q = (&q + q.transpose()) * 0.5;
        r = (&r + r.transpose()) * 0.5;
    }
    let discrete: bool = u.arbitrary()?;
    let result = if discrete { dlqr(&a, &b, &q, &r) } else { lqr(&a, &b, &q, &r) };
    if let Ok(solution) = result {
        assert!(solution.gain.iter().all(|v| v.is_finite()), "{solution:?}");
        assert!(solution.riccati.iter().all(|v| v.is_finite()), "{solution:?}");
        assert_eq!(solution.closed_loop_eigenvalues.len(), n);
        for e in &solution.closed_loop_eigenvalues {
            let stable = if discrete { e.norm() < 1.0 } else { e.re < 0.0 };
            assert!(stable, "{} gain not stabilising: {e} of {solution:?}", if discrete { "dlqr" } else { "lqr" });
        }
    }
    Ok(())
}
