//! Hostile artifacts: each crafted as an attacker
//! would, from the committed paper artifact, with a valid CRC; the loader
//! must refuse every one with the rule the compiler applies, and the
//! load-time proof must catch gains or certificates that were changed.
//! Each case was accepted by the loader of commit 40ed771.

use exo_runtime::core::artifact::{self, ArtifactError, Origin, MAX_ARTIFACT_LEN};
use exo_runtime::core::gains::{self, Gains};
use exo_runtime::core::load;
use exo_runtime::core::proof::{ModeProof, ProofError, ProofHeader};
use exo_runtime::core::settings::DerivativeGain;
use exo_runtime::LoadError;

fn paper_bytes() -> Vec<u8> {
    std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper.gains")).unwrap()
}

/// The paper artifact's body and proof section, as an attacker reads them
/// (postcard, no checks).
fn parts() -> (Gains, Vec<u8>, [u8; 32]) {
    let bytes = paper_bytes();
    let opened = artifact::open(&bytes).unwrap();
    let (g, proof) = postcard::take_from_bytes::<Gains>(opened.body).unwrap();
    (g, proof.to_vec(), opened.digest)
}

/// Frame a body and proof section with a valid CRC, no rule applied.
fn craft(g: &Gains, proof: &[u8], digest: &[u8; 32]) -> Vec<u8> {
    let mut out = vec![0u8; MAX_ARTIFACT_LEN];
    let n = artifact::seal(digest, &mut out, |body| {
        let used = postcard::to_slice(g, body).ok()?.len();
        body.get_mut(used..used + proof.len())?.copy_from_slice(proof);
        Some(used + proof.len())
    })
    .unwrap();
    out.truncate(n);
    out
}

/// The artifact with `edit` applied to its body, decoded.
fn edited(edit: impl FnOnce(&mut Gains)) -> Result<gains::CheckedGains, LoadError> {
    let (mut g, proof, digest) = parts();
    edit(&mut g);
    load::decode(&craft(&g, &proof, &digest))
}

/// The field a refusal names.
fn refused_field(r: Result<gains::CheckedGains, LoadError>) -> &'static str {
    match r {
        Err(LoadError::Invalid(v)) => v.field,
        other => panic!("expected a rule violation, got {other:?}"),
    }
}

fn proof_records(proof: &[u8], modes: usize) -> (ProofHeader, Vec<ModeProof>) {
    let (h, mut rest) = postcard::take_from_bytes::<ProofHeader>(proof).unwrap();
    let mut out = Vec::new();
    for _ in 0..modes {
        let (m, r) = postcard::take_from_bytes::<ModeProof>(rest).unwrap();
        out.push(m);
        rest = r;
    }
    (h, out)
}

fn proof_bytes(h: &ProofHeader, m: &[ModeProof]) -> Vec<u8> {
    let mut out = vec![0u8; MAX_ARTIFACT_LEN];
    let n = exo_runtime::core::proof::encode(h, m, &mut out).unwrap();
    out.truncate(n);
    out
}

#[test]
fn the_untouched_artifact_passes_and_crafting_changes_nothing_by_itself() {
    let (g, proof, digest) = parts();
    assert_eq!(craft(&g, &proof, &digest), paper_bytes());
    assert!(load::decode(&paper_bytes()).is_ok());
}

#[test]
fn changed_gains_fail_the_load_time_proof() {
    // Sign-flipped gains: every number in range, so only the proof can tell.
    // (40ed771 ran them: 8000 rad/s in 11 ticks.)
    let r = edited(|g| g.modes.iter_mut().for_each(|m| m.k.iter_mut().for_each(|k| *k = -*k)));
    assert!(matches!(r, Err(LoadError::Unproven(ProofError::Fails { .. }))), "{r:?}");
    // Subtler: the τ_i gain of one mode ×20; the others untouched.
    let r = edited(|g| g.modes[2].k[2] *= 20.0);
    assert!(matches!(r, Err(LoadError::Unproven(ProofError::Fails { mode: 2, .. }))), "{r:?}");
    // A gain on an absolute angle, a state the proof leaves out.
    let r = edited(|g| g.modes[1].k[4] = 1.0);
    assert_eq!(r.unwrap_err(), LoadError::Unproven(ProofError::GainOutsideProof { mode: 1, state: 4 }));
    // Huge gains are refused by the rule before the proof.
    assert_eq!(refused_field(edited(|g| g.modes[0].k[0] = 3e38)), "modes.k");
}

#[test]
fn a_forged_certificate_fails_whatever_it_claims() {
    let (mut g, proof, digest) = parts();
    // Bad gains with a flattering certificate: radius 0 claimed.
    g.certificate.mss_spectral_radius = 0.0;
    g.certificate.mss_spectral_radius_f32 = 0.0;
    g.modes.iter_mut().for_each(|m| m.k.iter_mut().for_each(|k| *k = -*k));
    assert!(matches!(load::decode(&craft(&g, &proof, &digest)), Err(LoadError::Unproven(_))));
    // An uncertainty scale of 3e38 is out of its range.
    assert_eq!(refused_field(edited(|g| g.certificate.uncertainty_scale = 3e38)), "certificate.uncertainty_scale");

    // The carried certificate itself forged: P̂ = I in every mode.
    let (g, proof, digest) = parts();
    let (h, mut records) = proof_records(&proof, g.modes.len());
    let n = h.kept.count_ones() as usize;
    for m in &mut records {
        m.p = (0..n).flat_map(|r| (r..n).map(move |c| if r == c { 1.0 } else { 0.0 })).collect();
    }
    let r = load::decode(&craft(&g, &proof_bytes(&h, &records), &digest));
    assert!(matches!(r, Err(LoadError::Unproven(ProofError::Fails { .. }))), "P̂ = I is no certificate here: {r:?}");
    // Scaled towards zero it proves nothing either (δ relative to P̂ ⪯ I).
    let (h, mut records) = proof_records(&proof, g.modes.len());
    records.iter_mut().for_each(|m| m.p.iter_mut().for_each(|v| *v *= 1e-9));
    let r = load::decode(&craft(&g, &proof_bytes(&h, &records), &digest));
    assert!(matches!(r, Err(LoadError::Unproven(ProofError::Fails { .. }))), "{r:?}");
    // Scaled up past P̂ ⪯ I.
    let (h, mut records) = proof_records(&proof, g.modes.len());
    records.iter_mut().for_each(|m| m.p.iter_mut().for_each(|v| *v *= 1e3));
    assert!(matches!(load::decode(&craft(&g, &proof_bytes(&h, &records), &digest)), Err(LoadError::Unproven(ProofError::Shape(_)))));
    // The model changed to suit the flipped gains is caught by the origin
    // (signature), not here; without the proof section nothing loads.
    assert_eq!(load::decode(&craft(&g, &[], &digest)).unwrap_err(), LoadError::Unproven(ProofError::Malformed));
    let mut long = proof.clone();
    long.push(0);
    assert_eq!(load::decode(&craft(&g, &long, &digest)).unwrap_err(), LoadError::Unproven(ProofError::Malformed));
}

#[test]
fn modes_must_agree_with_the_detector_and_be_named_plainly() {
    // One mode left: the chain, the phase map and the proof no longer fit.
    let (mut g, proof, digest) = parts();
    g.modes.truncate(1);
    assert_eq!(refused_field(load::decode(&craft(&g, &proof, &digest))), "human.phase_modes");
    g.phase_modes = [0; 5];
    assert_eq!(refused_field(load::decode(&craft(&g, &proof, &digest))), "chain");
    g.chain.truncate(1);
    g.chain[0] = [0.0; 8];
    g.chain[0][0] = 1.0;
    // Every rule holds now; the proof section still has five modes.
    assert_eq!(load::decode(&craft(&g, &proof, &digest)).unwrap_err(), LoadError::Unproven(ProofError::Malformed));

    // Names reversed: LR's gains would run in TSW.
    assert_eq!(
        refused_field(edited(|g| {
            let names: Vec<_> = g.modes.iter().map(|m| m.name.clone()).rev().collect();
            g.modes.iter_mut().zip(names).for_each(|(m, n)| m.name = n);
        })),
        "human.phase_modes"
    );
    assert_eq!(refused_field(edited(|g| g.modes[1].name = g.modes[0].name.clone())), "human.modes");
    assert_eq!(refused_field(edited(|g| g.modes[1].name = heapless::String::try_from("M\u{1b}[2J").unwrap())), "human.modes");
    // A chain that never leaves a mode the detector leaves.
    assert_eq!(
        refused_field(edited(|g| {
            g.chain[1] = [0.0; 8];
            g.chain[1][1] = 1.0;
        })),
        "chain"
    );
    // Phase map pointing past the modes.
    assert_eq!(refused_field(edited(|g| g.phase_modes[3] = 7)), "human.phase_modes");
}

#[test]
fn settings_that_switch_a_safety_check_off_are_refused() {
    assert_eq!(refused_field(edited(|g| g.limits.stale_after_s = 3e38)), "limits.stale_after_s");
    assert_eq!(refused_field(edited(|g| g.limits.max_identical_samples = 0)), "limits.max_identical_samples");
    // The drive's heartbeat watchdog (40ed771: 65535 ms, the drive never watched).
    assert_eq!(refused_field(edited(|g| g.can.heartbeat_timeout_ms = 65535)), "can.heartbeat_timeout_ms");
    assert_eq!(refused_field(edited(|g| g.can.heartbeat_timeout_ms = 0)), "can.heartbeat_timeout_ms");
    // ts_s from 1e-40 (40ed771 divided by a zero period) to 1 s.
    for ts in [1e-40, 5e-10, 0.2, 1.0, f32::NAN] {
        assert_eq!(refused_field(edited(|g| g.ts_s = ts)), "model.ts_s", "ts_s = {ts}");
    }
    assert_eq!(refused_field(edited(|g| g.outer.derivative_gain = DerivativeGain::Seconds(-0.1))), "outer.derivative_gain");
}

#[test]
fn sensor_frames_on_the_drive_s_identifiers_are_refused_by_the_bus_they_would_run_on() {
    // The core knows nothing of the bus: it accepts the artifact, and a
    // leg's bus refuses to be built from it (the clash is named at its
    // second use, the drive's COB-ID).
    let node = parts().0.can.epos_node_id as u16;
    let bus_refuses = |edit: fn(&mut Gains, u16)| {
        let g = edited(|g| edit(g, node)).expect("the core has no identifier rule");
        exo_runtime::bus::BusGains::check(&g).map(|_| ()).map_err(|v| v.field)
    };
    assert_eq!(bus_refuses(|g, node| g.can.ft_cob_id = 0x580 + node), Err("can.epos_node_id"));
    assert_eq!(bus_refuses(|g, node| g.can.link_cob_id = 0x600 + node), Err("can.epos_node_id"));
    assert_eq!(bus_refuses(|g, node| g.can.imu_cob_ids[2] = 0x580 + node), Err("can.epos_node_id"));
    assert_eq!(bus_refuses(|_, _| ()), Ok(()));
}

#[test]
fn the_compiler_refuses_the_same_settings_from_a_subject_file() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper.toml")).unwrap();
    let refused = |from: &str, to: &str| {
        assert!(text.contains(from), "paper.toml has `{from}`");
        let dir = std::env::temp_dir().join(format!("exo-hostile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{}.toml", to.len()));
        std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
        let e = exo_synth::params::Subject::load(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).ok();
        e
    };
    assert!(refused("heartbeat_timeout_ms = 100", "heartbeat_timeout_ms = 65535").contains("can.heartbeat_timeout_ms"));
    assert!(refused("max_identical_samples = 10", "max_identical_samples = 0").contains("limits.max_identical_samples"));
    assert!(refused("stale_after_s = 0.02", "stale_after_s = 3e38").contains("limits.stale_after_s"));
}

/// A key pair from a fixed seed (tests need no randomness).
fn key(seed: u8) -> ed25519_compact::KeyPair {
    ed25519_compact::KeyPair::from_seed(ed25519_compact::Seed::new([seed; 32]))
}

fn signed(bytes: &[u8], k: &ed25519_compact::KeyPair) -> Vec<u8> {
    let mut out = bytes.to_vec();
    out.resize(bytes.len() + artifact::SIGNATURE_LEN, 0);
    let n = artifact::append_signature(&mut out, bytes.len(), &k.pk, |m| *k.sk.sign(m, None)).unwrap();
    out.truncate(n);
    out
}

#[test]
fn origin_is_checked_against_the_trusted_keys() {
    let lab = key(1);
    let other = key(2);
    let unsigned = paper_bytes();
    let good = signed(&unsigned, &lab);
    assert_eq!(good, signed(&unsigned, &lab), "Ed25519 signing is deterministic: the artifact stays reproducible");
    let trusted = [*lab.pk];
    assert!(load::decode_trusted(&good, &trusted).is_ok());
    assert_eq!(load::decode_parts(&good).unwrap().origin, Origin::SignedBy(*lab.pk));
    // Unsigned, foreign, and a signature stripped: each refused with its reason.
    assert_eq!(load::decode_trusted(&unsigned, &trusted).unwrap_err(), LoadError::Artifact(ArtifactError::Unsigned));
    assert_eq!(
        load::decode_trusted(&signed(&unsigned, &other), &trusted).unwrap_err(),
        LoadError::Artifact(ArtifactError::UntrustedKey(*other.pk))
    );
    assert_eq!(load::decode_trusted(&good[..unsigned.len()], &trusted).unwrap_err(), LoadError::Artifact(ArtifactError::Unsigned));
    assert_eq!(load::decode_trusted(&good, &[]).unwrap_err(), LoadError::Artifact(ArtifactError::UntrustedKey(*lab.pk)));
    // A changed signature, or a key swapped in, is damage everywhere (even untrusted).
    let last = good.len() - 1;
    let mut b = good.clone();
    b[last] ^= 1;
    assert_eq!(load::decode(&b).unwrap_err(), LoadError::Artifact(ArtifactError::BadSignature));
    let mut b = good.clone();
    b[unsigned.len()..unsigned.len() + 32].copy_from_slice(&*other.pk);
    assert_eq!(load::decode(&b).unwrap_err(), LoadError::Artifact(ArtifactError::BadSignature));
    // A body changed after signing, its CRC made valid again: the signature covers it.
    let mut b = good.clone();
    b[100] ^= 0x10;
    let end = unsigned.len() - 4;
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI).checksum(&b[..end]);
    b[end..end + 4].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(load::decode(&b).unwrap_err(), LoadError::Artifact(ArtifactError::BadSignature));
    // Signing twice is refused (one signature per artifact).
    let mut twice = good.clone();
    twice.resize(good.len() + artifact::SIGNATURE_LEN, 0);
    assert!(artifact::append_signature(&mut twice, good.len(), &lab.pk, |m| *lab.sk.sign(m, None)).is_err());
}
