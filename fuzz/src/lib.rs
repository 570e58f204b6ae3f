//! Coverage-guided fuzz targets for every decoder of outside input. Each target feeds raw
//! bytes through the functions the server, the CLI and the trainer call, then through what
//! they do with an accepted value (conversion, validation, tokenization, metrics, loading the
//! network), so that a panic, an abort or a hang anywhere on that path is a finding.
//!
//! The AFL++ driver (`src/bin/amp-fuzz.rs`, feature `afl`) runs one target per process;
//! `tests/corpora.rs` replays the committed seed corpora and every regression input through
//! the same [`Target::run`] in the ordinary test run.

mod requests;
mod weights;
mod womd;

use std::path::PathBuf;

/// What a target made of its input: `Ok` if the whole path accepted it, else the refusal.
/// Both are fine; only a panic, an abort or a hang is a finding.
pub type Outcome = Result<(), String>;

/// One fuzz target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// TFRecord framing (the first byte picks raw bytes or records framed with correct
    /// checksums), each record then decoded as a `Scenario`.
    Tfrecord,
    /// A WOMD `Scenario`: decoded, converted to a scene, sent as a request and tokenized.
    Scenario,
    /// A binary protobuf `PredictRequest`, validated and tokenized as the server does.
    PredictProto,
    /// A proto3 JSON `PredictRequest` through the HTTP body decoder, then the same.
    PredictJson,
    /// A `MotionChallengeSubmission`, checked and scored against the two real scenarios.
    Submission,
    /// A weights file (its checksum set right first, so that the config and payload are
    /// reached), loaded into a network.
    Weights,
}

impl Target {
    /// Every target.
    pub const ALL: [Self; 6] = [
        Self::Tfrecord,
        Self::Scenario,
        Self::PredictProto,
        Self::PredictJson,
        Self::Submission,
        Self::Weights,
    ];

    /// The name on the command line and of its corpus folder.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tfrecord => "tfrecord",
            Self::Scenario => "scenario",
            Self::PredictProto => "predict-proto",
            Self::PredictJson => "predict-json",
            Self::Submission => "submission",
            Self::Weights => "weights",
        }
    }

    /// The target called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Runs the target on one input.
    pub fn run(self, data: &[u8]) -> Outcome {
        match self {
            Self::Tfrecord => womd::tfrecord(data),
            Self::Scenario => womd::scenario(data),
            Self::PredictProto => requests::predict_proto(data),
            Self::PredictJson => requests::predict_json(data),
            Self::Submission => womd::submission(data),
            Self::Weights => weights::weights(data),
        }
    }

    /// The committed seed corpus.
    pub fn corpus(self) -> PathBuf {
        fuzz_dir().join("corpus").join(self.name())
    }

    /// The inputs that once crashed this target (each kept as a regression test).
    pub fn regressions(self) -> PathBuf {
        fuzz_dir().join("regressions").join(self.name())
    }
}

fn fuzz_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared/data` beside the checkout, where the real WOMD files are.
pub fn shared_data() -> PathBuf {
    fuzz_dir().join("../../shared/data")
}
