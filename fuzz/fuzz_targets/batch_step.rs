//! A batch of envs under any config, seeds, resets, commands and snapshot round trips: every
//! call either returns `Err` or writes finite results, and never panics.

#![no_main]

mod common;

use arbitrary::{Result, Unstructured};
use common::{num, with_checksum};
use krang_env::env::batch::{AutoresetMode, Batch, StepArrays};
use krang_env::env::config::{EnvConfig, KickDistribution, ParamRange, RewardWeights};
use krang_env::env::slot::{ResetOverrides, StepInfo};
use krang_env::impulse::Impulse;
use krang_env::integrate::Stepper;
use krang_env::params::KrangParams;
use libfuzzer_sys::fuzz_target;

/// RK4 substeps one input may integrate over all its envs and steps (a few ms of work): the
/// env count and the step count are cut to fit, never the config itself.
const SUBSTEP_BUDGET: u64 = 200_000;

/// Most operations (steps, resets, reseeds, snapshots) per input.
const MAX_OPS: usize = 50;

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});

fn params(u: &mut Unstructured<'_>) -> Result<KrangParams> {
    let mut p = KrangParams::default();
    let names: Vec<&str> = KrangParams::field_names().collect();
    for name in names {
        if u.ratio(1, 4)? {
            let nominal = p.get(name).unwrap();
            p.set(name, num(u, if nominal == 0.0 { 0.1 } else { nominal })?).unwrap();
        }
    }
    Ok(p)
}

fn four(u: &mut Unstructured<'_>, nominal: [f64; 4]) -> Result<[f64; 4]> {
    Ok([num(u, nominal[0])?, num(u, nominal[1])?, num(u, nominal[2])?, num(u, nominal[3])?])
}

fn count(u: &mut Unstructured<'_>, nominal_high: u64) -> Result<u64> {
    Ok(if u.ratio(1, 8)? { u.arbitrary()? } else { u.int_in_range(0..=nominal_high)? })
}

fn config(u: &mut Unstructured<'_>) -> Result<EnvConfig> {
    let field_names: Vec<&str> = KrangParams::field_names().collect();
    let mut param_ranges = Vec::new();
    for _ in 0..u.int_in_range(0..=3)? {
        let field =
            if u.ratio(7, 8)? { u.choose(&field_names)?.to_string() } else { String::from(u.arbitrary::<&str>()?) };
        param_ranges.push(ParamRange { field, low: num(u, 0.9)?, high: num(u, 1.1)? });
    }
    let kick = if u.ratio(3, 4)? {
        Some(KickDistribution {
            probability: num(u, 0.5)?,
            magnitude: (num(u, 100.0)?, num(u, 2000.0)?),
            // Early kicks, so that the short episodes here meet them.
            start: (num(u, 0.004)?, num(u, 0.05)?),
            duration: num(u, 0.01)?,
            random_sign: u.arbitrary()?,
        })
    } else {
        None
    };
    Ok(EnvConfig {
        params: params(u)?,
        stepper: Stepper { control_period: num(u, 0.002)?, max_substep: num(u, 0.001)? },
        max_current: if u.ratio(3, 4)? { Some(num(u, 50.0)?) } else { None },
        phi_limit: num(u, 0.5)?,
        x_limit: if u.arbitrary()? { Some(num(u, 1.0)?) } else { None },
        max_episode_steps: if u.arbitrary()? { Some(count(u, 30)?) } else { None },
        action_repeat: count(u, 5)?,
        initial_state_range: four(u, [0.05, 0.1, 0.1, 0.1])?,
        noise_std: if u.arbitrary()? { four(u, [0.01, 0.01, 0.01, 0.01])? } else { [0.0; 4] },
        phi_bias: if u.arbitrary()? { num(u, 0.02)? } else { 0.0 },
        noise_std_range: None,
        phi_bias_range: None,
        kick,
        param_ranges,
        reward: RewardWeights {
            state_weights: four(u, [1.0; 4])?,
            current_weight: num(u, 1.0)?,
            cost_scale: num(u, 2500.0)?,
        },
    })
}

fn overrides(u: &mut Unstructured<'_>) -> Result<ResetOverrides> {
    Ok(ResetOverrides {
        initial_state: if u.arbitrary()? { Some(four(u, [0.1, 0.5, 0.2, 0.5])?) } else { None },
        impulse: if u.arbitrary()? {
            Some(if u.arbitrary()? {
                Some(Impulse { force: num(u, 1000.0)?, start: num(u, 0.004)?, duration: num(u, 0.01)? })
            } else {
                None
            })
        } else {
            None
        },
        params: if u.ratio(1, 4)? { Some(params(u)?) } else { None },
    })
}

/// A length of `n` most of the time, else one off.
fn length(u: &mut Unstructured<'_>, n: usize) -> Result<usize> {
    Ok(if u.ratio(15, 16)? { n } else { u.int_in_range(0..=n + 1)? })
}

fn assert_transition(what: &str, (observation, info): &(krang_env::dynamics::State, StepInfo)) {
    let StepInfo { state, current, force, time, .. } = info;
    let values = observation.iter().chain(state).chain([current, force, time]);
    assert!(values.clone().all(|v| v.is_finite()), "{what}: {observation:?} {info:?}");
    assert!(observation.iter().all(|&v| (v as f32).is_finite()), "{what}: float32 observation of {observation:?}");
}

fn assert_outputs(out: &StepArrays) {
    assert!(out.observation.iter().all(|v| v.is_finite()), "observation {:?}", out.observation);
    let floats = out.reward.iter().chain(&out.state).chain(&out.current).chain(&out.force).chain(&out.time);
    assert!(floats.clone().all(|v| v.is_finite()), "{out:?}");
}

fn assert_finals(batch: &Batch) {
    for env in batch.envs() {
        if let Some(t) = env.final_transition() {
            assert_transition("final transition", &t);
        }
    }
}

fn bits(out: &StepArrays) -> Vec<u64> {
    let f = out.observation.iter().map(|&v| u64::from(v.to_bits()));
    let g = out.reward.iter().chain(&out.state).chain(&out.current).chain(&out.force).chain(&out.time);
    let flags = out.terminated.iter().chain(&out.truncated).chain(&out.diverged).map(|&b| u64::from(b));
    f.chain(g.map(|v| v.to_bits())).chain(flags).collect()
}

fn commands(u: &mut Unstructured<'_>, n: usize) -> Result<Vec<f64>> {
    let len = length(u, n)?;
    if u.arbitrary()? {
        let c = num(u, 10.0)?;
        Ok(vec![c; len])
    } else {
        (0..len).map(|_| num(u, 10.0)).collect()
    }
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let config = config(u)?;
    let mode = *u.choose(&[AutoresetMode::NextStep, AutoresetMode::SameStep, AutoresetMode::Disabled])?;
    let mut n = u.int_in_range(1..=64usize)?;
    let valid = config.validate().is_ok();
    let per_env = config.stepper.substeps_per_period().saturating_mul(config.action_repeat).max(1);
    if valid {
        // Validation bounds one env step at MAX_SUBSTEPS_PER_STEP substeps.
        assert!(per_env <= krang_env::integrate::MAX_SUBSTEPS_PER_STEP, "{config:?}");
        n = n.min((SUBSTEP_BUDGET / per_env).max(1) as usize);
    }
    let mut batch = match Batch::new(config.clone(), n, mode, 1) {
        Ok(batch) => batch,
        Err(_) => {
            assert!(!valid, "a validated config was refused");
            return Ok(());
        }
    };
    assert!(valid, "Batch::new accepted a config that validate() refuses");
    // Kick edges add at most a few substeps per period: count a step as per_env + 4 per env.
    let mut budget = SUBSTEP_BUDGET;
    let step_cost = (per_env + 4).saturating_mul(n as u64);
    for _ in 0..MAX_OPS {
        if u.is_empty() {
            break;
        }
        match u.int_in_range(0u8..=9)? {
            0..=4 => {
                if budget < step_cost {
                    // Out of work for this input.
                    if step_cost > SUBSTEP_BUDGET && budget == SUBSTEP_BUDGET {
                        budget = 0;
                    } else {
                        continue;
                    }
                } else {
                    budget -= step_cost;
                }
                let commands = commands(u, n)?;
                let mut out = StepArrays::zeros(n);
                let before = batch.snapshot();
                match batch.step(&commands, out.outputs()) {
                    Ok(ended) => {
                        assert_outputs(&out);
                        assert_finals(&batch);
                        assert!(ended <= n);
                    }
                    Err(_) => assert_eq!(batch.snapshot(), before, "a refused step changed the batch"),
                }
            }
            5 => {
                let mask = if u.arbitrary()? {
                    let len = length(u, n)?;
                    Some((0..len).map(|_| u.arbitrary()).collect::<Result<Vec<bool>>>()?)
                } else {
                    None
                };
                let count = if u.arbitrary()? { 1 } else { length(u, n)? };
                let overrides = (0..count).map(|_| overrides(u)).collect::<Result<Vec<_>>>()?;
                let before = batch.snapshot();
                match batch.reset(mask.as_deref(), &overrides) {
                    Ok(results) => {
                        assert_eq!(results.len(), n);
                        results.iter().for_each(|t| assert_transition("reset", t));
                    }
                    Err(_) => assert_eq!(batch.snapshot(), before, "a refused reset changed the batch"),
                }
            }
            6 => {
                let seeds = (0..u.int_in_range(0..=4)?)
                    .map(|_| Ok((u.int_in_range(0..=n)?, u.arbitrary()?)))
                    .collect::<Result<Vec<_>>>()?;
                let _ = batch.seed(&seeds);
            }
            7 => {
                let seeds = (0..length(u, n)?).map(|_| u.arbitrary()).collect::<Result<Vec<u64>>>()?;
                let mask = if u.arbitrary()? {
                    Some((0..length(u, n)?).map(|_| u.arbitrary()).collect::<Result<Vec<bool>>>()?)
                } else {
                    None
                };
                let _ = batch.seed_gymnasium(&seeds, mask.as_deref());
            }
            8 => {
                // A snapshot restores into a fresh batch, which then steps bit-identically.
                let bytes = batch.snapshot();
                let mut twin = Batch::new(config.clone(), n, mode, 1).expect("the same config builds twice");
                twin.restore(&bytes).expect("a batch's own snapshot restores");
                assert_eq!(twin.snapshot(), bytes, "a restored batch snapshots as its source");
                batch.restore(&bytes).expect("a batch's own snapshot restores into itself");
                assert_eq!(batch.snapshot(), bytes);
                if budget >= 2 * step_cost {
                    budget -= 2 * step_cost;
                    let commands = commands(u, n)?;
                    let (mut a, mut b) = (StepArrays::zeros(n), StepArrays::zeros(n));
                    let ra = batch.step(&commands, a.outputs());
                    let rb = twin.step(&commands, b.outputs());
                    assert_eq!(ra.is_ok(), rb.is_ok());
                    if ra.is_ok() {
                        assert_outputs(&a);
                        assert_eq!(bits(&a), bits(&b), "a restored batch steps as its source");
                        assert_eq!(batch.snapshot(), twin.snapshot());
                    }
                }
            }
            _ => {
                // A snapshot with some bytes or floats changed and its checksum redone: refused
                // with nothing changed, or accepted and then stepping as any batch must.
                let good = batch.snapshot();
                let mut body = good[..good.len() - 8].to_vec();
                for _ in 0..u.int_in_range(1..=4)? {
                    let at = u.choose_index(body.len())?;
                    if u.arbitrary()? || at + 8 > body.len() {
                        body[at] = u.arbitrary()?;
                    } else {
                        let v = num(u, f64::from_le_bytes(body[at..at + 8].try_into().unwrap()))?;
                        body[at..at + 8].copy_from_slice(&v.to_le_bytes());
                    }
                }
                let bytes = if u.ratio(15, 16)? { with_checksum(body) } else { body };
                if batch.restore(&bytes).is_err() {
                    assert_eq!(batch.snapshot(), good, "a refused snapshot changed the batch");
                }
            }
        }
    }
    Ok(())
}
