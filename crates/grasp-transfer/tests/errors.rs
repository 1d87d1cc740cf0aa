//! Each family of [`grasp_transfer::Error`] variants that replaced the former
//! `Invalid(String)` is produced by the bad input it describes and carries that input's data
//! (the tests match the variant and its fields, not the message).

use candle_core::{DType, Device, Tensor};
use grasp_transfer::alignment::{AlignmentConfig, chamfer, self_alignment};
use grasp_transfer::parts::{PoolConfig, part_instance};
use grasp_transfer::{
    Error, PartDataset, PartInstance, PartModel, TrainConfig, TransferConfig, train,
    validate_candidates,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{Category, PartKind};

fn instance() -> PartInstance {
    PartInstance {
        surface: vec![[0.1, 0.0, 0.0]; 20],
        sdf_points: vec![[0.2, 0.0, 0.0]; 20],
        sdf_values: vec![0.1; 20],
    }
}

#[test]
fn transfer_settings_out_of_range_name_the_setting_and_value() {
    let mut c = TransferConfig::smoke();
    c.steps = 0;
    assert!(matches!(
        c.validate(),
        Err(Error::CountOutOfRange {
            field: "steps",
            value: 0,
            lo: 1,
            ..
        })
    ));

    let mut c = TransferConfig::smoke();
    c.lr = f64::NAN;
    match c.validate() {
        Err(Error::NotPositive {
            field: "learning rate",
            value,
            bound: "> 0",
        }) => assert!(value.is_nan()),
        other => panic!("{other:?}"),
    }

    let mut c = TransferConfig::smoke();
    c.init_scale_range = (2.0, 1.0);
    assert!(matches!(
        c.validate(),
        Err(Error::RangeOutOfOrder {
            field: "start scales",
            lo: 2.0,
            hi: 1.0,
            ..
        })
    ));

    let mut c = TransferConfig::smoke();
    c.search_support = (0.5, 1.5);
    assert!(matches!(
        c.validate(),
        Err(Error::RangeOutOfOrder {
            lo: 0.5,
            hi: 1.5,
            ..
        })
    ));

    let mut c = TransferConfig::smoke();
    c.mesh_level = f32::INFINITY;
    assert!(matches!(
        c.validate(),
        Err(Error::MeshLevelNotFinite { value }) if value == f64::INFINITY
    ));

    let c = TransferConfig::smoke();
    assert!(matches!(
        c.check_hypotheses(usize::MAX, "a test"),
        Err(Error::TooManyHypotheses { ref source_of, hypotheses: usize::MAX, .. })
            if source_of == "a test"
    ));
}

#[test]
fn bad_part_datasets_name_the_instance() {
    assert!(matches!(
        PartDataset::new(Vec::new()),
        Err(Error::EmptyDataset)
    ));

    let mut empty = instance();
    empty.surface.clear();
    assert!(matches!(
        PartDataset::new(vec![instance(), empty]),
        Err(Error::EmptyInstance {
            index: 1,
            surface: 0,
            sdf: 20
        })
    ));

    let mut short = instance();
    short.sdf_values.pop();
    assert!(matches!(
        PartDataset::new(vec![short]),
        Err(Error::SdfValueCount {
            index: 0,
            points: 20,
            values: 19
        })
    ));

    let mut nan = instance();
    nan.sdf_values[3] = f32::NAN;
    assert!(matches!(
        PartDataset::new(vec![instance(), instance(), nan]),
        Err(Error::NonFiniteSample { index: 2 })
    ));
}

#[test]
fn training_settings_that_do_not_fit_the_dataset_are_refused() {
    let dataset = PartDataset::new(vec![instance(), instance()]).unwrap();
    let mut cfg = TrainConfig::smoke();
    cfg.instances = 3;
    cfg.batch_size = 3;
    let mut model = PartModel::new("test", &cfg, &Device::Cpu).unwrap();
    assert!(matches!(
        train(&mut model, &dataset, None, &mut |_| true),
        Err(Error::NotEnoughInstances { need: 3, have: 2 })
    ));

    let mut cfg = TrainConfig::smoke();
    cfg.instances = 2;
    cfg.batch_size = 5;
    let mut model = PartModel::new("test", &cfg, &Device::Cpu).unwrap();
    assert!(matches!(
        train(&mut model, &dataset, None, &mut |_| true),
        Err(Error::BatchShape {
            batch_size: 5,
            instances: 2,
            ..
        })
    ));

    let mut cfg = TrainConfig::smoke();
    cfg.latent_init_std = f64::INFINITY;
    assert!(matches!(
        PartModel::new("test", &cfg, &Device::Cpu),
        Err(Error::LatentInitStd { value }) if value == f64::INFINITY
    ));
}

#[test]
fn shapes_candidates_and_parts_that_do_not_fit_are_refused_with_their_data() {
    let dev = Device::Cpu;
    let points = Tensor::zeros((2, 5, 3), DType::F32, &dev).unwrap();
    let twists = Tensor::zeros((2, 6), DType::F32, &dev).unwrap();
    let scales = Tensor::ones((3, 1), DType::F32, &dev).unwrap();
    match grasp_transfer::model::to_canonical(&points, &twists, &scales) {
        Err(Error::ShapeMismatch {
            what: "to_canonical scales",
            found,
            ..
        }) => assert_eq!(found, "[3, 1]"),
        other => panic!("{other:?}"),
    }

    let cloud: Vec<Point3<f64>> = (0..200)
        .map(|i| {
            let a = i as f64 * 0.1;
            Point3::new(0.05 * a.cos(), 0.05 * a.sin(), 0.001 * i as f64)
        })
        .collect();
    let bad = Isometry3::from_parts(
        Translation3::new(f64::NAN, 0.0, 0.0),
        UnitQuaternion::identity(),
    );
    assert!(matches!(
        validate_candidates(
            &cloud,
            &[Isometry3::identity(), bad],
            &TransferConfig::smoke()
        ),
        Err(Error::NonFiniteCandidate { index: 1 })
    ));

    let bowl = sdf_data::generate(Category::Bowl, &mut ChaCha8Rng::seed_from_u64(1));
    assert!(matches!(
        part_instance(
            &bowl,
            PartKind::Handle,
            &PoolConfig::smoke(),
            &mut ChaCha8Rng::seed_from_u64(2)
        ),
        Err(Error::NoSuchPart {
            category: "bowl",
            part: "handle"
        })
    ));
}

#[test]
fn geometry_failures_keep_their_sdf_data_cause() {
    assert!(matches!(
        chamfer(&[], &[Point3::origin()]),
        Err(Error::Geometry {
            context: "chamfer",
            source: sdf_data::Error::Empty { what: "points", .. },
        })
    ));

    let mut cfg = AlignmentConfig::smoke();
    cfg.train.instances = 1;
    assert!(matches!(
        self_alignment(Category::Mug, &cfg, 0),
        Err(Error::TooFewInstances { got: 1 })
    ));
}
