//! Writes the seed corpora (`fuzz/corpus/TARGET/`) from the real files in `../shared/data`:
//! real and SUMO scenarios cut down to a few tracks and map features (AFL++ works best on
//! inputs of kilobytes, not megabytes), requests made from them, the shipped example request,
//! real and baseline submissions, and the weights file of a minimal network.

use std::{fs, path::Path};

use amp_fuzz::{Target, shared_data};
use amp_network::{AmpNetwork, Anchors, weights};
use amp_proto::amp::v1 as pb;
use amp_scene::{PolylineChunking, config::AmpConfig};
use amp_womd::{
    baseline::Baseline, pb as womd_pb, read_scenarios, scenario_to_scene,
    submission::read_submission, tfrecord::TfRecordWriter,
};
use burn::prelude::Device;
use prost::Message;

/// Encoded size a cut-down scenario stays under (the framed TFRecord seed's u16 lengths).
const MAX_SCENARIO_BYTES: usize = 40_000;
/// Tracks kept besides the ones to predict and the SDC.
const OTHER_TRACKS: usize = 4;

fn main() -> anyhow::Result<()> {
    let data = shared_data();
    let mut scenarios = Vec::new();
    for file in [
        "womd/motion_data_one_scenario.tfrecord",
        "womd/womd_scenario_input.tfrecord",
        "womd/real6/scenarios.tfrecord",
    ] {
        scenarios.extend(read_scenarios(&data.join(file))?);
    }
    scenarios.extend(
        read_scenarios(&data.join("womd/metrics/sumo40/scenarios.tfrecord"))?
            .into_iter()
            .take(4),
    );
    let small: Vec<womd_pb::Scenario> = scenarios.iter().map(cut_down).collect();

    for target in Target::ALL {
        let dir = target.corpus();
        if dir.exists() {
            fs::remove_dir_all(&dir)?;
        }
        fs::create_dir_all(&dir)?;
    }
    let write = |target: Target, name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        fs::write(target.corpus().join(name), bytes)?;
        Ok(())
    };

    for (i, scenario) in small.iter().enumerate() {
        let bytes = scenario.encode_to_vec();
        write(Target::Scenario, &format!("scenario-{i}"), &bytes)?;
        let mut raw = vec![0u8];
        raw.extend(framed(&[&bytes])?);
        write(Target::Tfrecord, &format!("raw-{i}"), &raw)?;
        let scene = scenario_to_scene(scenario, &PolylineChunking::default())?;
        let request = pb::PredictRequest {
            scene: Some(scene.to_proto()),
            options: Some(pb::PredictOptions {
                horizon_tokens: Some(4),
                ..Default::default()
            }),
        };
        write(
            Target::PredictProto,
            &format!("scene-{i}"),
            &request.encode_to_vec(),
        )?;
        write(
            Target::PredictJson,
            &format!("scene-{i}.json"),
            &serde_json::to_vec(&request)?,
        )?;
    }
    let mut chunks = vec![1u8];
    for scenario in small.iter().take(2) {
        let bytes = scenario.encode_to_vec();
        chunks.extend(u16::try_from(bytes.len())?.to_le_bytes());
        chunks.extend(bytes);
    }
    write(Target::Tfrecord, "chunks-2", &chunks)?;

    let example =
        fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../server/examples/predict.json"))?;
    write(Target::PredictJson, "example.json", &example)?;
    let request: pb::PredictRequest = serde_json::from_slice(&example)?;
    write(Target::PredictProto, "example", &request.encode_to_vec())?;

    let scored = read_scenarios(&data.join("womd/metrics/real/scenarios.tfrecord"))?;
    let real = read_submission(&data.join("womd/metrics/real/submission.binproto"))?;
    write(Target::Submission, "real", &real.encode_to_vec())?;
    for (i, baseline) in Baseline::all().iter().enumerate() {
        write(
            Target::Submission,
            &format!("baseline-{i}"),
            &baseline.submission(&scored).encode_to_vec(),
        )?;
    }

    let config = minimal_config();
    let device = Device::flex();
    let network = AmpNetwork::new(&config, &Anchors::spread(&config), &device);
    write(
        Target::Weights,
        "minimal.ampw",
        &weights::to_bytes(&network, "minimal")?,
    )?;

    for target in Target::ALL {
        println!(
            "{}: {} seeds",
            target.name(),
            fs::read_dir(target.corpus())?.count()
        );
    }
    Ok(())
}

/// `scenario` with only its tracks to predict, the SDC and a few others (indices rewritten),
/// and as many map features as fit in [`MAX_SCENARIO_BYTES`].
fn cut_down(scenario: &womd_pb::Scenario) -> womd_pb::Scenario {
    let mut keep: Vec<usize> = scenario
        .tracks_to_predict
        .iter()
        .filter_map(|r| usize::try_from(r.track_index()).ok())
        .chain(usize::try_from(scenario.sdc_track_index()).ok())
        .collect();
    let others: Vec<usize> = (0..scenario.tracks.len())
        .filter(|i| !keep.contains(i))
        .take(OTHER_TRACKS)
        .collect();
    keep.extend(others);
    keep.sort_unstable();
    keep.dedup();
    let new_index = |old: i32| {
        usize::try_from(old)
            .ok()
            .and_then(|o| keep.iter().position(|&k| k == o))
            .and_then(|n| i32::try_from(n).ok())
    };
    let mut small = womd_pb::Scenario {
        tracks: keep
            .iter()
            .filter_map(|&i| scenario.tracks.get(i).cloned())
            .collect(),
        sdc_track_index: scenario.sdc_track_index.and_then(new_index),
        tracks_to_predict: scenario
            .tracks_to_predict
            .iter()
            .filter_map(|r| {
                Some(womd_pb::RequiredPrediction {
                    track_index: Some(new_index(r.track_index())?),
                    ..*r
                })
            })
            .collect(),
        objects_of_interest: Vec::new(),
        dynamic_map_states: Vec::new(),
        map_features: Vec::new(),
        ..scenario.clone()
    };
    for feature in &scenario.map_features {
        small.map_features.push(feature.clone());
        if small.encoded_len() > MAX_SCENARIO_BYTES {
            small.map_features.pop();
            break;
        }
    }
    small
}

/// `records` framed as a TFRecord file.
fn framed(records: &[&[u8]]) -> std::io::Result<Vec<u8>> {
    let mut writer = TfRecordWriter::new(Vec::new());
    for record in records {
        writer.write_record(record)?;
    }
    writer.finish()
}

/// The smallest network the config rules allow (a weights seed of kilobytes).
fn minimal_config() -> AmpConfig {
    AmpConfig {
        name: "minimal".into(),
        hidden: 8,
        heads: 1,
        pose_hidden: 4,
        fourier_bands: 1,
        modes: 2,
        short_modes: 1,
        ..AmpConfig::tiny()
    }
}
