//! An ensemble of vision students on one frozen encoder: every member
//! keeps its own history of `[z_t, s̄_t]` and the action flown is the mean
//! of the members' actions (a deep ensemble, Lakshminarayanan et al. 2017).
//!
//! Students distilled with different DAgger seeds from the same teacher
//! and encoder fly the same line on clean views but can fail a disturbed
//! view in different places; averaging their actions keeps the part they
//! agree on. The image is encoded once per step, so a member costs one
//! TCN forward, not one encoder pass.

use byol_encoder::Encoder;
use gate_render::ImageBatch;
use race_env::{Policy, PolicyInput};

use crate::error::{PolicyError, Result};
use crate::student::{check_pair, step_features, vision_act};
use crate::tcn::{StepHistory, TcnStudent};

/// Vision students sharing one frozen encoder; acts with their mean action.
pub struct StudentEnsemble {
    encoder: Encoder,
    members: Vec<TcnStudent>,
    histories: Vec<StepHistory>,
    name: String,
}

impl std::fmt::Debug for StudentEnsemble {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StudentEnsemble")
            .field("members", &self.members.len())
            .finish_non_exhaustive()
    }
}

impl StudentEnsemble {
    /// An ensemble of `members` on `encoder`. No member is an
    /// [`PolicyError::Config`] error; a member that does not read the
    /// encoder's embedding or the env's student state is
    /// [`PolicyError::Incompatible`], naming the member by its index.
    pub fn new(members: Vec<TcnStudent>, encoder: Encoder) -> Result<Self> {
        if members.is_empty() {
            return Err(PolicyError::Config(
                "StudentEnsemble: needs at least one member".into(),
            ));
        }
        for (k, m) in members.iter().enumerate() {
            check_pair(m, &encoder).map_err(|e| match e {
                PolicyError::Incompatible {
                    what,
                    student,
                    other,
                } => PolicyError::Incompatible {
                    what: format!("{what} of ensemble member {k}"),
                    student,
                    other,
                },
                e => e,
            })?;
        }
        let histories = members
            .iter()
            .map(|m| StepHistory::new(0, m.config().history, m.config().input_dim()))
            .collect();
        Ok(Self {
            encoder,
            members,
            histories,
            name: "student ensemble".into(),
        })
    }

    /// Sets the name used in reports (default `student ensemble`).
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    /// Number of members.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// No members (never true of a constructed ensemble).
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// The members.
    pub fn members(&self) -> &[TcnStudent] {
        &self.members
    }

    /// The shared frozen encoder.
    pub fn encoder(&self) -> &Encoder {
        &self.encoder
    }

    /// The per-step inputs `[z_t, s̄_t]` of a batch (`n × input_dim`): the
    /// shared encoder's embedding of each image beside its student state,
    /// computed once for all members.
    pub fn step_features(&self, images: &ImageBatch, student_state: &[f32]) -> Result<Vec<f32>> {
        step_features(&self.encoder, images, student_state)
    }

    /// Appends one step of features (`n × input_dim`) to every member's
    /// histories.
    pub fn push(&mut self, features: &[f32]) {
        for (m, h) in self.members.iter().zip(&mut self.histories) {
            let cfg = m.config();
            let c = cfg.input_dim();
            let n = features.len() / c;
            if h.len() != n {
                *h = StepHistory::new(n, cfg.history, c);
            }
            for i in 0..n {
                h.push(i, &features[i * c..(i + 1) * c]);
            }
        }
    }

    /// Each member's actions from its current histories, member-major
    /// (`members × n × 4`).
    pub fn member_actions(&self) -> Result<Vec<Vec<f32>>> {
        self.members
            .iter()
            .zip(&self.histories)
            .map(|(m, h)| {
                let x = m.normalized_windows(&h.windows())?;
                Ok(m.forward(&x)?.action.flatten_all()?.to_vec1()?)
            })
            .collect()
    }

    /// The mean of the members' actions (`n × 4`) from the current
    /// histories.
    pub fn act_from_history(&self, actions: &mut [f32]) -> Result<()> {
        let all = self.member_actions()?;
        for a in &all {
            if a.len() != actions.len() {
                return Err(PolicyError::Shape {
                    what: "action buffer".into(),
                    expected: format!("{}", a.len()),
                    got: format!("{}", actions.len()),
                });
            }
        }
        let k = all.len() as f32;
        for (j, out) in actions.iter_mut().enumerate() {
            *out = all.iter().map(|a| a[j]).sum::<f32>() / k;
        }
        Ok(())
    }

    /// Forgets env `i`'s past in every member.
    pub fn reset_env(&mut self, i: usize) {
        for h in &mut self.histories {
            if i < h.len() {
                h.reset(i);
            }
        }
    }
}

impl Policy for StudentEnsemble {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> race_env::Result<()> {
        vision_act("student ensemble", input, |images| {
            let f = self.step_features(images, input.student_state)?;
            self.push(&f);
            self.act_from_history(actions)
        })
    }

    fn reset(&mut self, env: usize) {
        self.reset_env(env);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::student::VisionStudent;
    use crate::tcn::TcnConfig;
    use byol_encoder::EncoderConfig;
    use race_env::{STUDENT_STATE_DIM, TEACHER_OBS_DIM};

    fn encoder() -> Encoder {
        Encoder::new(EncoderConfig::default(), 0).expect("encoder")
    }

    fn tcn(seed: u64, enc: &Encoder) -> TcnStudent {
        let cfg = TcnConfig {
            embedding_dim: enc.config().embedding_dim(),
            channels: 8,
            history: 4,
            ..TcnConfig::default()
        };
        TcnStudent::new(cfg, seed).expect("tcn")
    }

    fn images(n: usize, s: usize, shade: u8) -> ImageBatch {
        let mut b = ImageBatch::zeros(n, s, s);
        for (k, p) in b.data.iter_mut().enumerate() {
            *p = shade.wrapping_add((k % 251) as u8);
        }
        b
    }

    /// Drives a policy through `steps` steps of a fixed image sequence.
    fn fly(p: &mut dyn Policy, n: usize, steps: usize, s: usize) -> Vec<Vec<f32>> {
        let state: Vec<f32> = (0..n * STUDENT_STATE_DIM)
            .map(|k| 0.1 * (k % 7) as f32)
            .collect();
        let obs = vec![0.0; n * TEACHER_OBS_DIM];
        let mut out = Vec::new();
        for t in 0..steps {
            let img = images(n, s, (t * 17) as u8);
            let input = PolicyInput {
                n,
                teacher_obs: &obs,
                student_state: &state,
                images: Some(&img),
                privileged: &[],
            };
            let mut a = vec![0.0; n * 4];
            p.act(&input, &mut a).expect("act");
            out.push(a);
        }
        out
    }

    #[test]
    fn the_ensemble_flies_the_mean_of_its_members() {
        let enc = encoder();
        let s = enc.config().image_size;
        // Seeded initialisation: `tcn(k, …)` twice is the same network.
        let mut sa = VisionStudent::new(tcn(1, &enc), encoder()).unwrap();
        let mut sb = VisionStudent::new(tcn(2, &enc), encoder()).unwrap();
        let mut e = StudentEnsemble::new(vec![tcn(1, &enc), tcn(2, &enc)], enc).unwrap();
        assert_eq!(e.len(), 2);
        let (ya, yb, ye) = (
            fly(&mut sa, 3, 6, s),
            fly(&mut sb, 3, 6, s),
            fly(&mut e, 3, 6, s),
        );
        let mut differ = 0.0f32;
        for t in 0..6 {
            for j in 0..12 {
                let mean = 0.5 * (ya[t][j] + yb[t][j]);
                assert!((ye[t][j] - mean).abs() < 1e-5, "step {t}, {j}");
                differ = differ.max((ya[t][j] - yb[t][j]).abs());
            }
        }
        // Two seeds act differently, so the mean is not either member.
        assert!(differ > 1e-3, "members act alike: {differ}");
    }

    #[test]
    fn an_ensemble_of_one_is_the_student() {
        let enc = encoder();
        let s = enc.config().image_size;
        let mut single = VisionStudent::new(tcn(3, &enc), encoder()).unwrap();
        let mut e = StudentEnsemble::new(vec![tcn(3, &enc)], enc).unwrap();
        assert_eq!(fly(&mut single, 2, 5, s), fly(&mut e, 2, 5, s));
        // A reset forgets the past: the same steps again give the same actions.
        e.reset(0);
        e.reset(1);
        single.reset(0);
        single.reset(1);
        assert_eq!(fly(&mut single, 2, 3, s), fly(&mut e, 2, 3, s));
    }

    #[test]
    fn bad_ensembles_are_typed_errors() {
        let enc = encoder();
        let e = StudentEnsemble::new(Vec::new(), encoder()).unwrap_err();
        assert!(matches!(e, PolicyError::Config(_)), "{e}");
        let wrong = TcnStudent::new(
            TcnConfig {
                embedding_dim: enc.config().embedding_dim() + 1,
                channels: 8,
                history: 4,
                ..TcnConfig::default()
            },
            0,
        )
        .unwrap();
        let e = StudentEnsemble::new(vec![tcn(0, &enc), wrong], enc).unwrap_err();
        assert!(e.to_string().contains("ensemble member 1"), "{e}");
    }
}
