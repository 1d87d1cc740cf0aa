//! Each family of [`experiments::Error`] variants that replaced the former `Invalid(String)` is
//! produced by the bad input it describes and carries that input's data (the tests match the
//! variant and its fields, not the message).

use experiments::Error;
use experiments::figure::RgbImage;
use experiments::grasp::{ViewProtocol, observe, render_views};
use grasp_transfer::TransferConfig;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{Category, PartKind};

fn preset() -> String {
    toml::to_string(&TransferConfig::smoke()).unwrap()
}

#[test]
fn a_users_config_file_is_refused_at_its_line_and_column() {
    let e = experiments::config::parse_over::<TransferConfig>(
        &preset(),
        "steps = 3\n\nno_such_key = 1\n",
        "mine.toml",
    )
    .unwrap_err();
    match e {
        Error::ConfigAt {
            origin,
            line,
            column,
            text,
            ..
        } => {
            assert_eq!(origin, "mine.toml");
            assert_eq!((line, column), (3, 1));
            assert_eq!(text, "no_such_key = 1");
        }
        other => panic!("{other:?}"),
    }
    let e = experiments::config::parse_over::<TransferConfig>(&preset(), "steps = \"x\"\n", "m")
        .unwrap_err();
    assert!(matches!(e, Error::ConfigAt { line: 1, .. }), "{e:?}");
    let e = experiments::config::parse_over::<TransferConfig>("steps = [", "", "m").unwrap_err();
    assert!(matches!(e, Error::PresetParse { .. }), "{e:?}");
}

#[test]
fn bad_view_protocols_and_missing_parts_carry_their_data() {
    let mug = sdf_data::generate(Category::Mug, &mut ChaCha8Rng::seed_from_u64(1));
    let mut protocol = ViewProtocol::new(32);
    protocol.views = 0;
    protocol.max_shift_m = -0.5;
    assert!(matches!(
        render_views(&mug, &protocol, &mut ChaCha8Rng::seed_from_u64(2)),
        Err(Error::ViewProtocol {
            views: 0,
            max_shift_m: -0.5,
            ..
        })
    ));

    let bowl = sdf_data::generate(Category::Bowl, &mut ChaCha8Rng::seed_from_u64(1));
    assert!(matches!(
        observe(
            &bowl,
            PartKind::Handle,
            &ViewProtocol::new(32),
            &mut ChaCha8Rng::seed_from_u64(2)
        ),
        Err(Error::NoSuchPart {
            category: "bowl",
            part: "handle"
        })
    ));
}

#[test]
fn a_picture_whose_bytes_do_not_match_its_size_is_refused_with_both() {
    let e = RgbImage::new(4, 3, vec![0; 35]).unwrap_err();
    assert!(matches!(
        e,
        Error::PictureSize {
            width: 4,
            height: 3,
            bytes: 35
        }
    ));
}
