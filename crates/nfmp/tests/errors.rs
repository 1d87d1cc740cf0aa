//! Each family of [`nfmp::Error`] variants that replaced the former `Config(String)` is
//! produced by the bad input it describes and carries that input's data (the tests match the
//! variant and its fields, not the message).

use candle_core::{DType, Device, Tensor};
use nfmp::{
    CnmpCondition, CnmpConfig, Demonstration, Error, InferConfig, NfmpConfig, NfmpModel,
    ProMpConfig, SceneImage, TrainConfig, Trajectory, fit_tp_promp, train_cnmp,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// `n` demonstrations of 2 joints and 10 steps on `size`² images, task parameter `i / n`.
fn demos(n: usize, size: usize) -> Vec<Demonstration> {
    (0..n)
        .map(|i| {
            let p = i as f64 / n as f64;
            let t: Vec<f64> = (0..10).map(|k| k as f64 / 9.0).collect();
            let q = t.iter().flat_map(|&t| [p * t, 1.0 - t]).collect();
            Demonstration {
                name: format!("d{i}"),
                scene: SceneImage::new(size, size, vec![(40 * i) as u8; size * size * 3]).unwrap(),
                trajectory: Trajectory::new(t, q, 2).unwrap(),
                task_params: Some(vec![p]),
            }
        })
        .collect()
}

#[test]
fn settings_out_of_range_name_the_setting_and_value() {
    let mut c = TrainConfig::official();
    c.epochs = 0;
    assert!(matches!(
        c.validate(),
        Err(Error::CountOutOfRange {
            field: "training epochs",
            value: 0,
            lo: 1,
            ..
        })
    ));

    let mut c = InferConfig::official();
    c.lr = -1.0;
    assert!(matches!(
        c.validate(),
        Err(Error::NotPositive {
            field: "inference learning rate",
            value: -1.0,
            bound: "> 0"
        })
    ));

    let mut c = TrainConfig::official();
    c.validation.steps = 0;
    match c.validate() {
        Err(Error::ValidationSettings { source }) => assert!(matches!(
            *source,
            Error::CountOutOfRange {
                field: "inference steps",
                value: 0,
                ..
            }
        )),
        other => panic!("{other:?}"),
    }
}

#[test]
fn model_shapes_that_do_not_fit_are_refused_with_their_data() {
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut cfg = NfmpConfig::official(2, 16, 16, 3, 20);
    cfg.hidden = 0;
    assert!(matches!(
        NfmpModel::new(&cfg, &mut rng, &dev),
        Err(Error::ZeroSized { what: "model", .. })
    ));

    let mut cfg = NfmpConfig::official(2, 16, 16, 3, 20);
    cfg.hidden = 8;
    cfg.latent_dim = 4;
    cfg.hyper_hidden = 4;
    cfg.joint_offset = vec![1.0, 2.0, 3.0];
    assert!(matches!(
        NfmpModel::new(&cfg, &mut rng, &dev),
        Err(Error::JointOffsetLength { values: 3, dof: 2 })
    ));
    cfg.joint_offset = vec![1.0, f64::NAN];
    match NfmpModel::new(&cfg, &mut rng, &dev) {
        Err(Error::JointOffsetNotFinite { offset }) => {
            assert_eq!(offset[0], 1.0);
            assert!(offset[1].is_nan());
        }
        other => panic!("{:?}", other.err()),
    }

    cfg.joint_offset = Vec::new();
    let model = NfmpModel::new(&cfg, &mut rng, &dev).unwrap();
    let z = Tensor::zeros((2, 4), DType::F32, &dev).unwrap();
    let x = Tensor::zeros((2, 5, 3), DType::F32, &dev).unwrap();
    match model.scene(&z, &x, 1.0, 1.0) {
        Err(Error::ShapeMismatch {
            what: "scene points",
            found,
            ..
        }) => assert_eq!(found, "[2, 5, 3]"),
        other => panic!("{:?}", other.err()),
    }
}

#[test]
fn baselines_refuse_bad_settings_and_parameters_with_their_data() {
    let cfg = ProMpConfig {
        basis: 0,
        ..ProMpConfig::default()
    };
    assert!(matches!(
        fit_tp_promp(&demos(3, 8), &cfg),
        Err(Error::NoBasisFunctions)
    ));

    let promp = fit_tp_promp(&demos(3, 8), &ProMpConfig::default()).unwrap();
    let t: Vec<f64> = (0..10).map(|k| k as f64 / 9.0).collect();
    assert!(matches!(
        promp.predict(&[0.1, 0.2], &t),
        Err(Error::TaskParamCount {
            given: 2,
            fitted: 1
        })
    ));

    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut c = CnmpConfig::new(CnmpCondition::TaskParams);
    c.iterations = 0;
    assert!(matches!(
        train_cnmp(&demos(3, 8), &c, &mut rng, &Device::Cpu),
        Err(Error::ZeroSized { what: "cnmp", .. })
    ));

    let c = CnmpConfig::new(CnmpCondition::Image);
    assert!(matches!(
        train_cnmp(&demos(3, 12), &c, &mut rng, &Device::Cpu),
        Err(Error::CnnImageSize {
            width: 12,
            height: 12,
            size: 12
        })
    ));
}
