//! Golden vectors: the first 64 keystream samples of the paper key, as f64 bit patterns.
//!
//! These pin the map's evaluation order and the software sine (`libm::sin`). If this test fails,
//! the keystream changed: every transmitter and receiver built from different versions would
//! disagree. Do not regenerate the table to make it pass; find the change that altered the bits.
//! The same table is printed in `docs/chaos.md`.

use robosync_chaos::{ChaosKey, Keystream};

/// s(0) … s(63) of `ChaosKey::paper()` (masked component x_a1), `f64::to_bits`.
const PAPER_KEYSTREAM_BITS: [u64; 64] = [
    0x3ff0_0000_0000_0000,
    0xbcb1_a626_3314_5c07,
    0xbfe5_9d64_f5c3_d198,
    0x3fda_1397_2483_31c0,
    0x3fe8_2031_33e8_c2d2,
    0xbfc6_eab4_dab7_777d,
    0x3fd3_e981_fdd3_60d8,
    0xbfec_3702_1c63_a606,
    0xbfed_bd47_d138_ac0f,
    0x3fe5_2b53_bc8d_ffe2,
    0xbfeb_cb9b_bdd4_c7c6,
    0x3fe0_a01a_3c28_8f34,
    0x3fef_c4b1_436b_71c1,
    0x3fed_c9b5_cc74_b122,
    0x3fef_9e09_dab0_66d7,
    0xbfef_fc43_f429_f67f,
    0x3fe7_6ada_7597_7cd4,
    0x3fe9_1517_c935_9a00,
    0x3fef_7fcc_1506_5133,
    0x3fef_ebde_a1be_25b9,
    0x3fe8_26b8_bd17_0eda,
    0xbfee_cb8f_2e48_ad8d,
    0x3fef_a6d3_d074_8024,
    0x3fd2_b58d_9c48_5a62,
    0xbfee_b7f5_9bd8_e78a,
    0x3fe7_e8d2_db96_413b,
    0xbfef_7a44_2971_37e4,
    0xbfee_0004_2889_1de1,
    0xbfb5_b8ac_9190_3b4c,
    0xbfb8_c9dc_ca3e_dfb2,
    0xbfa9_da17_5d35_1c1a,
    0xbfef_ffec_229b_fb67,
    0x3fea_bdd4_10c4_ef7e,
    0xbfd0_1554_3a32_e7a3,
    0x3fea_d2db_fdd7_3199,
    0x3fe8_5236_d035_4849,
    0x3fe3_f43b_9d5c_9a1e,
    0x3fc9_7bd8_7447_a43e,
    0x3faf_efb3_3453_8884,
    0x3feb_2536_02c3_9f88,
    0xbfee_d15b_c903_3a71,
    0x3fef_ef73_337f_d994,
    0x3fef_834d_aafa_d1ca,
    0x3fe1_af31_27c7_f390,
    0xbfe7_f7ca_400f_cf57,
    0xbfc3_0458_fb42_6856,
    0xbfd0_523e_324c_b2f3,
    0xbfee_4ca3_80e9_797a,
    0x3fdd_e5e7_6935_5230,
    0xbfec_452c_3f83_492d,
    0x3fed_fdc9_178d_d4d8,
    0x3fef_bba7_6c8e_3241,
    0x3fcd_c937_65ed_c9ea,
    0xbfed_3736_e0cc_bdae,
    0xbfe0_df5b_fa0c_3eeb,
    0xbfde_8e34_8c1a_2b5c,
    0x3fe3_f469_54fc_feb5,
    0x3fe6_8295_c264_c284,
    0x3feb_4a71_f9db_011e,
    0xbfef_fa23_9406_80cb,
    0x3fef_40de_167a_b310,
    0x3fea_45d8_5a25_b93e,
    0x3fe5_83c2_460d_dcae,
    0xbfc5_9349_d839_618c,
];

#[test]
fn paper_key_first_64_samples_are_bit_exact() {
    let mut ks = Keystream::new(&ChaosKey::paper(), 0);
    for (k, &expected) in PAPER_KEYSTREAM_BITS.iter().enumerate() {
        let got = ks.sample(k as u64).unwrap();
        assert_eq!(
            got.to_bits(),
            expected,
            "s({k}) = {got:e} = {:#018x}, pinned {:#018x} = {:e}",
            got.to_bits(),
            expected,
            f64::from_bits(expected)
        );
    }
}

#[test]
fn golden_vectors_do_not_depend_on_access_pattern() {
    // Jump straight to the end, then read back through the cache.
    let mut ks = Keystream::new(&ChaosKey::paper(), 63);
    assert_eq!(ks.sample(63).unwrap().to_bits(), PAPER_KEYSTREAM_BITS[63]);
    for k in (0..64).rev() {
        assert_eq!(
            ks.sample(k).unwrap().to_bits(),
            PAPER_KEYSTREAM_BITS[k as usize]
        );
    }
}

#[test]
fn keystream_is_bounded_by_one_for_k_at_least_one() {
    // x_a1(k) = sin(x_a2(k-1)) with the paper's C: the mask A·s is bounded by A.
    for &bits in &PAPER_KEYSTREAM_BITS[1..] {
        assert!(f64::from_bits(bits).abs() <= 1.0);
    }
}
