//! An ensemble of vision students on frozen encoders: every member keeps
//! its own history of `[z_t, s̄_t]` and the action flown is the mean of the
//! members' actions (a deep ensemble, Lakshminarayanan et al. 2017).
//!
//! Students distilled with different DAgger seeds from the same teacher
//! and encoder fly the same line on clean views but can fail a disturbed
//! view in different places; averaging their actions keeps the part they
//! agree on. Members that read the same encoder share its pass: each image
//! is encoded once per distinct encoder ([`StudentEnsemble::with_encoders`]
//! for members on several), so a member costs one TCN forward.

use byol_encoder::Encoder;
use gate_render::ImageBatch;
use race_env::{Policy, PolicyInput, STUDENT_STATE_DIM};

use crate::error::{PolicyError, Result};
use crate::student::{check_pair, step_features, vision_act};
use crate::tcn::{StepHistory, TcnStudent};

/// Vision students on one or more frozen encoders; acts with their mean
/// action.
pub struct StudentEnsemble {
    encoders: Vec<Encoder>,
    members: Vec<TcnStudent>,
    /// Index into `encoders` of each member's encoder.
    member_encoder: Vec<usize>,
    histories: Vec<StepHistory>,
    name: String,
}

impl std::fmt::Debug for StudentEnsemble {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StudentEnsemble")
            .field("members", &self.members.len())
            .field("encoders", &self.encoders.len())
            .finish_non_exhaustive()
    }
}

impl StudentEnsemble {
    /// An ensemble of `members` on one `encoder`. No member is an
    /// [`PolicyError::Config`] error; a member that does not read the
    /// encoder's embedding or the env's student state is
    /// [`PolicyError::Incompatible`], naming the member by its index.
    pub fn new(members: Vec<TcnStudent>, encoder: Encoder) -> Result<Self> {
        let members = members.into_iter().map(|m| (0, m)).collect();
        Self::with_encoders(vec![encoder], members)
    }

    /// An ensemble whose members read different encoders: `members` pairs
    /// each student with the index of its encoder in `encoders`. Every
    /// encoder embeds each image once per step, whatever the number of
    /// members on it. No member, an encoder index out of range, or an
    /// encoder no member reads is a [`PolicyError::Config`] error; a member
    /// that does not read its encoder's embedding is
    /// [`PolicyError::Incompatible`], naming the member by its index.
    pub fn with_encoders(
        encoders: Vec<Encoder>,
        members: Vec<(usize, TcnStudent)>,
    ) -> Result<Self> {
        if members.is_empty() {
            return Err(PolicyError::Config(
                "StudentEnsemble: needs at least one member".into(),
            ));
        }
        if let Some(first) = encoders.first() {
            let side = first.config().image_size;
            if let Some((i, e)) = encoders
                .iter()
                .enumerate()
                .find(|(_, e)| e.config().image_size != side)
            {
                return Err(PolicyError::Config(format!(
                    "StudentEnsemble: every encoder must read one image size (one camera renders for all); encoder 0 reads {side} px, encoder {i} {} px",
                    e.config().image_size
                )));
            }
        }
        let mut used = vec![false; encoders.len()];
        for (k, (e, m)) in members.iter().enumerate() {
            let encoder = encoders.get(*e).ok_or_else(|| {
                PolicyError::Config(format!(
                    "StudentEnsemble: member {k} reads encoder {e}, but there are {}",
                    encoders.len()
                ))
            })?;
            used[*e] = true;
            check_pair(m, encoder).map_err(|err| match err {
                PolicyError::Incompatible {
                    what,
                    student,
                    other,
                } => PolicyError::Incompatible {
                    what: format!("{what} of ensemble member {k}"),
                    student,
                    other,
                },
                err => err,
            })?;
        }
        if let Some(e) = used.iter().position(|u| !u) {
            return Err(PolicyError::Config(format!(
                "StudentEnsemble: no member reads encoder {e}"
            )));
        }
        let (member_encoder, members): (Vec<usize>, Vec<TcnStudent>) = members.into_iter().unzip();
        let histories = members
            .iter()
            .map(|m| StepHistory::new(0, m.config().history, m.config().input_dim()))
            .collect();
        Ok(Self {
            encoders,
            members,
            member_encoder,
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

    /// Side in pixels of the square images every member's encoder reads.
    pub fn image_size(&self) -> usize {
        self.encoders[0].config().image_size
    }

    /// The frozen encoders (one unless built by
    /// [`StudentEnsemble::with_encoders`]).
    pub fn encoders(&self) -> &[Encoder] {
        &self.encoders
    }

    /// The index into [`StudentEnsemble::encoders`] of member `k`'s encoder
    /// (panics if `k` is not a member).
    pub fn member_encoder(&self, k: usize) -> usize {
        self.member_encoder[k]
    }

    /// The per-step inputs of a batch of `n` images, computed once for all
    /// members: for each encoder in turn, its embedding of each image
    /// beside the student state (`n × (d_e + state)`, the blocks
    /// concatenated encoder after encoder; with one encoder, exactly a
    /// single student's `[z_t, s̄_t]`).
    pub fn step_features(&self, images: &ImageBatch, student_state: &[f32]) -> Result<Vec<f32>> {
        let mut out = Vec::new();
        for e in &self.encoders {
            out.extend(step_features(e, images, student_state)?);
        }
        Ok(out)
    }

    /// Appends one step of [`StudentEnsemble::step_features`] to every
    /// member's histories, each member reading its own encoder's block.
    /// Features of the wrong length are a [`PolicyError::Shape`] error.
    pub fn push(&mut self, features: &[f32]) -> Result<()> {
        let dims: Vec<usize> = self
            .encoders
            .iter()
            .map(|e| e.config().embedding_dim() + STUDENT_STATE_DIM)
            .collect();
        let per_env: usize = dims.iter().sum();
        if !features.len().is_multiple_of(per_env) {
            return Err(PolicyError::Shape {
                what: "ensemble step features".into(),
                expected: format!(
                    "a multiple of {per_env} floats (all encoders' [z, s] of one env)"
                ),
                got: format!("{}", features.len()),
            });
        }
        let n = features.len() / per_env;
        let mut starts = Vec::with_capacity(dims.len());
        let mut at = 0;
        for d in &dims {
            starts.push(at);
            at += n * d;
        }
        for ((m, h), &e) in self
            .members
            .iter()
            .zip(&mut self.histories)
            .zip(&self.member_encoder)
        {
            let cfg = m.config();
            let c = dims[e];
            let block = &features[starts[e]..starts[e] + n * c];
            if h.len() != n {
                *h = StepHistory::new(n, cfg.history, c);
            }
            for i in 0..n {
                h.push(i, &block[i * c..(i + 1) * c]);
            }
        }
        Ok(())
    }

    /// Each member's actions from its current histories, member-major
    /// (`members × n × 4`). The members run side by side on rayon's
    /// threads; each member's actions are the same whichever thread runs
    /// it, and they come back in member order.
    pub fn member_actions(&self) -> Result<Vec<Vec<f32>>> {
        use rayon::prelude::*;
        self.members
            .par_iter()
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
            self.push(&f)?;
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
    fn members_on_two_encoders_fly_the_mean_of_their_students() {
        let (e0, e1) = (
            encoder(),
            Encoder::new(EncoderConfig::default(), 7).unwrap(),
        );
        let s = e0.config().image_size;
        let mut sa = VisionStudent::new(tcn(1, &e0), encoder()).unwrap();
        let mut sb = VisionStudent::new(
            tcn(2, &e1),
            Encoder::new(EncoderConfig::default(), 7).unwrap(),
        )
        .unwrap();
        let mut sc = VisionStudent::new(tcn(3, &e0), encoder()).unwrap();
        // Member order need not follow the encoders'.
        let mut e = StudentEnsemble::with_encoders(
            vec![e0, e1],
            vec![
                (0, tcn(1, &encoder())),
                (1, tcn(2, &encoder())),
                (0, tcn(3, &encoder())),
            ],
        )
        .unwrap();
        assert_eq!(
            (e.len(), e.encoders().len(), e.member_encoder(1)),
            (3, 2, 1)
        );
        let (ya, yb, yc, ye) = (
            fly(&mut sa, 2, 5, s),
            fly(&mut sb, 2, 5, s),
            fly(&mut sc, 2, 5, s),
            fly(&mut e, 2, 5, s),
        );
        for t in 0..5 {
            for j in 0..8 {
                let mean = (ya[t][j] + yb[t][j] + yc[t][j]) / 3.0;
                assert!((ye[t][j] - mean).abs() < 1e-5, "step {t}, {j}");
            }
        }
        // The second encoder's embedding is its own: its member on the
        // first encoder acts otherwise.
        let mut wrong = VisionStudent::new(tcn(2, &encoder()), encoder()).unwrap();
        let yw = fly(&mut wrong, 2, 5, s);
        let differ = (0..5)
            .flat_map(|t| (0..8).map(move |j| (t, j)))
            .map(|(t, j)| (yw[t][j] - yb[t][j]).abs())
            .fold(0.0f32, f32::max);
        assert!(differ > 1e-4, "the two encoders embed alike: {differ}");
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
        // An encoder index past the list, an encoder nobody reads.
        let e = StudentEnsemble::with_encoders(vec![encoder()], vec![(1, tcn(0, &encoder()))])
            .unwrap_err();
        assert!(
            matches!(e, PolicyError::Config(_)) && e.to_string().contains("member 0"),
            "{e}"
        );
        let e = StudentEnsemble::with_encoders(
            vec![encoder(), encoder()],
            vec![(0, tcn(0, &encoder()))],
        )
        .unwrap_err();
        assert!(e.to_string().contains("no member reads encoder 1"), "{e}");
        // Encoders of two image sizes (one camera renders for all).
        let e96 = Encoder::new(
            EncoderConfig {
                image_size: 96,
                ..Default::default()
            },
            1,
        )
        .unwrap();
        let e = StudentEnsemble::with_encoders(
            vec![encoder(), e96],
            vec![(0, tcn(0, &encoder())), (1, tcn(1, &encoder()))],
        )
        .unwrap_err();
        assert!(e.to_string().contains("encoder 1 96 px"), "{e}");
        // Features of no whole number of envs.
        let mut one = StudentEnsemble::new(vec![tcn(0, &encoder())], encoder()).unwrap();
        let e = one.push(&[0.0; 5]).unwrap_err();
        assert!(matches!(e, PolicyError::Shape { .. }), "{e}");
    }
}
