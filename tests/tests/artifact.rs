//! The artifact across crates: exo-synth writes it, exo-runtime (no_std)
//! reads it back, and refuses every kind of damage with its own error.

use exo_runtime::core::artifact::{ArtifactError, FORMAT_MAJOR, HEADER_LEN, MAX_ARTIFACT_LEN};
use exo_runtime::core::load;
use exo_runtime::LoadError;
use exo_synth::params::Subject;
use std::path::Path;

fn paper_bytes() -> Vec<u8> {
    std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper.gains")).unwrap()
}

const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// Recompute the trailer so a deliberate change reaches the later checks.
fn reseal(bytes: &mut [u8]) {
    let end = bytes.len() - 4;
    let c = CRC32C.checksum(&bytes[..end]);
    bytes[end..].copy_from_slice(&c.to_le_bytes());
}

#[test]
fn synthesised_gains_arrive_intact_in_the_runtime() {
    let s = Subject::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper.toml"))).unwrap();
    let d = exo_synth::design::compile(&s).unwrap();
    let bytes = exo_synth::artifact::encode(&d).unwrap();
    let g = load::decode(&bytes).unwrap();
    assert_eq!(g.modes.len(), 5);
    for (a, m) in g.modes.iter().enumerate() {
        assert_eq!(m.name.as_str(), s.human.modes[a]);
        assert_eq!(m.k, d.k_f32[a]);
        // paper.toml fixes one K_d for every mode (its [outer] comment says why).
        assert!((g.derived().outer_kd[a] - 0.12).abs() < 1e-7, "outer.derivative_gain = 0.12");
    }
    // With "eq18" each mode uses the paper's K_d = B_h / B_a.
    let mut eq18 = s.clone();
    eq18.outer.derivative_gain = exo_runtime::core::settings::DerivativeGain::Eq18;
    let g18 = load::decode(&exo_synth::artifact::encode(&exo_synth::design::compile(&eq18).unwrap()).unwrap()).unwrap();
    for a in 0..g18.modes.len() {
        assert!((g18.derived().outer_kd[a] as f64 - s.human.b_h[a] / s.attachment.b_a).abs() < 1e-7, "eq. (18): K_d = B_h/B_a");
    }
    // The detector's phases use the modes of their names.
    assert_eq!(g.phase_modes, [0, 1, 2, 3, 4]);
    assert_eq!(load::digest(&bytes).unwrap(), s.digest());
    assert!((g.chain[0][0] - 0.9).abs() < 1e-7 && (g.chain[0][1] - 0.1).abs() < 1e-7);
    assert!(g.certificate.mss_spectral_radius_f32 < 1.0);
    assert_eq!(g.mode_index("ISW"), Some(3));
}

#[test]
fn every_kind_of_damage_has_its_own_error() {
    let good = paper_bytes();
    assert!(load::decode(&good).is_ok());

    assert!(matches!(load::decode(&good[..10]), Err(LoadError::Artifact(ArtifactError::TooShort { len: 10 }))));
    assert!(matches!(load::decode(&vec![0u8; MAX_ARTIFACT_LEN + 1]), Err(LoadError::Artifact(ArtifactError::TooLong { .. }))));

    let mut b = good.clone();
    b[0] = b'X';
    reseal(&mut b);
    assert_eq!(load::decode(&b), Err(LoadError::Artifact(ArtifactError::BadMagic)));

    let mut b = good.clone();
    b[8..10].copy_from_slice(&(FORMAT_MAJOR + 1).to_le_bytes());
    reseal(&mut b);
    assert!(
        matches!(load::decode(&b), Err(LoadError::Artifact(ArtifactError::UnsupportedVersion { major, .. })) if major == FORMAT_MAJOR + 1)
    );

    let mut b = good.clone();
    b[10] ^= 1; // a newer minor version still decodes
    reseal(&mut b);
    assert!(load::decode(&b).is_ok());

    let mut b = good.clone();
    b[12] ^= 1;
    reseal(&mut b);
    assert!(matches!(load::decode(&b), Err(LoadError::Artifact(ArtifactError::LengthMismatch { .. }))));

    let mut b = good.clone();
    let last = b.len() - 1;
    b[last] ^= 0x80;
    assert!(matches!(load::decode(&b), Err(LoadError::Artifact(ArtifactError::BadChecksum { .. }))));

    let mut b = good.clone();
    b.truncate(b.len() - 5);
    assert!(load::decode(&b).is_err());
}

#[test]
fn non_finite_and_out_of_range_values_are_refused_even_with_a_valid_checksum() {
    let good = paper_bytes();
    let g = load::decode(&good).unwrap();
    // Find the first gain of the first mode in the body and make it NaN.
    let k0 = g.modes[0].k[0].to_le_bytes();
    let pos = good[HEADER_LEN..].windows(4).position(|w| w == k0).unwrap() + HEADER_LEN;
    let mut b = good.clone();
    b[pos..pos + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    reseal(&mut b);
    assert!(matches!(load::decode(&b), Err(LoadError::Invalid(v)) if v.field == "modes.k"));

    // Out-of-range values cannot even become checked gains: a chain row
    // that no longer sums to one, a certificate that does not prove
    // stability, thresholds the gait detector relies on.
    let field = |edit: fn(&mut exo_runtime::Gains)| {
        let mut raw = g.clone().into_inner();
        edit(&mut raw);
        exo_runtime::CheckedGains::new(raw).map(|_| ()).map_err(|v| v.field)
    };
    assert_eq!(field(|g| g.chain[1][1] = 0.5), Err("chain"));
    assert_eq!(field(|g| g.certificate.mss_spectral_radius_f32 = 1.01), Err("certificate.mss_spectral_radius_f32"));
    assert_eq!(field(|g| g.gait.r2 = g.gait.r1 + 1.0), Err("gait.r2"));
}

#[test]
fn encode_decode_round_trips_and_is_deterministic() {
    let g = load::decode(&paper_bytes()).unwrap();
    let bytes = paper_bytes();
    let parts = load::decode_parts(&bytes).unwrap();
    let mut buf = vec![0u8; MAX_ARTIFACT_LEN];
    let n = load::encode(&g, parts.proof, &parts.digest, &mut buf).unwrap();
    assert_eq!(&buf[..n], &paper_bytes()[..], "re-encoding the decoded artifact gives the same bytes");
    let mut small = vec![0u8; 600];
    assert_eq!(load::encode(&g, parts.proof, &parts.digest, &mut small), Err(ArtifactError::BufferTooSmall));
}

#[test]
fn every_single_bit_flip_and_every_truncation_is_refused() {
    let good = paper_bytes();
    for i in 0..good.len() {
        for bit in 0..8 {
            let mut b = good.clone();
            b[i] ^= 1 << bit;
            assert!(load::decode(&b).is_err(), "bit {bit} of byte {i} flipped and still accepted");
        }
    }
    for len in 0..good.len() {
        assert!(load::decode(&good[..len]).is_err(), "truncated to {len} bytes and still accepted");
    }
}

#[test]
fn arbitrary_bytes_never_panic() {
    let mut seed = 5u64;
    let mut next = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 33) as u8
    };
    let good = paper_bytes();
    for n in 0..20_000 {
        // Random garbage, and valid framing around a random body.
        let len = (next() as usize * 7) % 900;
        let mut b: Vec<u8> = (0..len).map(|_| next()).collect();
        if n % 2 == 0 && b.len() > HEADER_LEN + 4 {
            b[..HEADER_LEN].copy_from_slice(&good[..HEADER_LEN]);
            let body = (b.len() - HEADER_LEN - 4) as u32;
            b[12..16].copy_from_slice(&body.to_le_bytes());
            reseal(&mut b);
        }
        let _ = load::decode(&b);
    }
}

/// schemas/artifact.md states every load-time rule: each field a rule in
/// the runtime names (a string literal like "limits.stale_after_s" in the
/// rule sources) appears in it, in backticks.
#[test]
fn the_format_document_names_every_field_a_rule_checks() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let doc = std::fs::read_to_string(format!("{root}/schemas/artifact.md")).unwrap();
    let sections = [
        "model",
        "outer",
        "estimator",
        "gait",
        "limits",
        "can",
        "baseline",
        "human",
        "modes",
        "chain",
        "robot",
        "attachment",
        "certificate",
    ];
    let mut fields = std::collections::BTreeSet::new();
    for file in ["runtime/src/core/settings.rs", "runtime/src/core/gains.rs", "runtime/src/bus/ids.rs"] {
        let text = std::fs::read_to_string(format!("{root}/{file}")).unwrap();
        for (i, literal) in text.split('"').enumerate() {
            let plain =
                !literal.is_empty() && literal.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'.');
            let section = literal.split('.').next().unwrap_or("");
            if i % 2 == 1 && plain && sections.contains(&section) && (literal.contains('.') || ["chain"].contains(&literal)) {
                fields.insert(literal.to_string());
            }
        }
    }
    assert!(fields.len() > 40, "the scan finds the rule fields: {fields:?}");
    let missing: Vec<_> = fields.iter().filter(|f| !doc.contains(&format!("`{f}`"))).collect();
    assert!(missing.is_empty(), "schemas/artifact.md does not state the rules of {missing:?}");
}

/// The format document's title names the version the runtime reads (it
/// said 11.0 for a while after the runtime moved to 12).
#[test]
fn the_format_document_states_the_current_version() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let doc = std::fs::read_to_string(format!("{root}/schemas/artifact.md")).unwrap();
    let title = doc.lines().next().unwrap_or("");
    let version = format!("version {}.{}", exo_runtime::core::artifact::FORMAT_MAJOR, exo_runtime::core::artifact::FORMAT_MINOR);
    assert!(title.ends_with(&version), "schemas/artifact.md's title {title:?} does not end with {version:?}");
}

/// The fuzzers start from the current format: their seeds are the paper
/// artifact and its body (refresh them after a format change).
#[test]
fn the_fuzz_seeds_are_the_current_artifact() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let seed = std::fs::read(format!("{root}/fuzz/corpus/artifact_decode/paper.gains")).unwrap();
    assert_eq!(seed, paper_bytes(), "cp gains/paper.gains fuzz/corpus/artifact_decode/");
    let body = std::fs::read(format!("{root}/fuzz/corpus/artifact_body/paper.body")).unwrap();
    assert_eq!(
        &body[..],
        exo_runtime::core::artifact::open(&seed).unwrap().body,
        "fuzz/corpus/artifact_body/paper.body is the paper artifact's body"
    );
}
