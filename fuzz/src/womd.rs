//! The WOMD readers: TFRecord framing, `Scenario` decoding and conversion, submissions.

use std::sync::LazyLock;

use amp_proto::amp::v1 as pb;
use amp_scene::PolylineChunking;
use amp_womd::{
    decode_scenario,
    metrics::{MetricsConfig, compute_metrics},
    pb as womd_pb, read_scenarios, scenario_to_scene,
    submission::decode_submission,
    summary::ScenarioSummary,
    tfrecord::{TfRecordReader, TfRecordWriter},
};

use crate::{Outcome, requests::validate, shared_data};

/// Records longer than this are refused, as the trainer's reader refuses them: a fuzzed
/// length must not make the harness allocate gigabytes.
const MAX_RECORD_BYTES: u64 = 1 << 20;

pub(crate) fn tfrecord(data: &[u8]) -> Outcome {
    let Some((&mode, rest)) = data.split_first() else {
        return Err("empty input".into());
    };
    let bytes = if mode & 1 == 1 {
        framed(rest)?
    } else {
        rest.to_vec()
    };
    let mut reader =
        TfRecordReader::new(bytes.as_slice(), "fuzz").with_max_record_bytes(MAX_RECORD_BYTES);
    while let Some(record) = reader.read_record().map_err(|e| e.to_string())? {
        // A record that is not a scenario is the reader's caller's refusal, not the reader's.
        let _ = scenario(&record.data);
    }
    Ok(())
}

/// `rest` as a sequence of (u16 LE length, bytes) chunks, written as TFRecord records with
/// correct checksums, so that mutations reach past the CRC checks.
fn framed(mut rest: &[u8]) -> Result<Vec<u8>, String> {
    let mut writer = TfRecordWriter::new(Vec::new());
    while let [a, b, tail @ ..] = rest {
        let n = usize::from(u16::from_le_bytes([*a, *b])).min(tail.len());
        let (record, tail) = tail.split_at(n);
        writer.write_record(record).map_err(|e| e.to_string())?;
        rest = tail;
    }
    writer.finish().map_err(|e| e.to_string())
}

pub(crate) fn scenario(data: &[u8]) -> Outcome {
    let scenario = decode_scenario(data, "fuzz", 0).map_err(|e| e.to_string())?;
    let _ = ScenarioSummary::of(&scenario);
    let scene =
        scenario_to_scene(&scenario, &PolylineChunking::default()).map_err(|e| e.to_string())?;
    validate(&pb::PredictRequest {
        scene: Some(scene.to_proto()),
        options: None,
    })
}

/// The two real scenarios the official metrics were computed for.
#[allow(clippy::expect_used)] // without them every submission is refused and nothing is scored
static SCORED: LazyLock<Vec<womd_pb::Scenario>> = LazyLock::new(|| {
    read_scenarios(&shared_data().join("womd/metrics/real/scenarios.tfrecord"))
        .expect("the real scenarios in ../shared/data/womd/metrics/real")
});

pub(crate) fn submission(data: &[u8]) -> Outcome {
    let submission = decode_submission(data, "fuzz").map_err(|e| e.to_string())?;
    compute_metrics(&MetricsConfig::challenge(), &SCORED, &submission)
        .map(|_| ())
        .map_err(|e| e.to_string())
}
