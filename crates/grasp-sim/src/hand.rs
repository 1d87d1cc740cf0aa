//! A parallel-jaw hand read from URDF ([`Hand::from_chain`], [`Hand::panda`]): the hand link's
//! collision shapes, its two prismatic finger joints with their links' shapes, and the grasp
//! frame, all as the URDF states them.
//!
//! Nothing here is copied from the URDF by hand: shapes, joint frames, axes, limits, efforts and
//! velocities come from the [`robot_io::Chain`] that `urdf-rs` parsed. A URDF has no friction
//! and (this workspace's Panda) no inertias; those are trial parameters ([`crate::TrialConfig`]).

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use robot_io::{Chain, Geometry, JointKind};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A convex primitive of the hand, in its shape frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Primitive {
    /// A box centred on its frame.
    Box {
        /// Half extents (m).
        half_extents: Vector3<f64>,
    },
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// A cylinder along the frame's z axis (URDF convention).
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half of the length along z (m).
        half_length: f64,
    },
    /// A capsule along the frame's z axis (URDF convention).
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Half of the cylindrical part's length along z (m).
        half_length: f64,
    },
}

/// A collision shape of a hand link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandShape {
    /// The link it belongs to.
    pub link: String,
    /// The shape frame in the link frame.
    pub link_from_shape: Isometry3<f64>,
    /// The shape.
    pub primitive: Primitive,
}

/// One finger: a prismatic joint on the hand and the shapes of its link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Finger {
    /// The joint's URDF name.
    pub joint: String,
    /// The finger link's URDF name.
    pub link: String,
    /// The joint frame in the hand frame (URDF `<origin>`).
    pub hand_from_joint: Isometry3<f64>,
    /// The joint axis in the joint frame (URDF `<axis>`).
    pub axis: Unit<Vector3<f64>>,
    /// Joint value with the hand closed (the URDF lower limit), m.
    pub closed_m: f64,
    /// Joint value with the hand open (the URDF upper limit), m.
    pub open_m: f64,
    /// Force limit (URDF `effort`), N.
    pub effort_n: f64,
    /// Speed limit (URDF `velocity`), m/s.
    pub velocity_m_s: f64,
    /// Collision shapes of the finger link.
    pub shapes: Vec<HandShape>,
}

impl Finger {
    /// The finger link's frame in the hand frame at joint value `travel_m`.
    pub fn hand_from_link(&self, travel_m: f64) -> Isometry3<f64> {
        self.hand_from_joint * Translation3::from(self.axis.into_inner() * travel_m)
    }
}

/// A parallel-jaw hand: the hand body, two fingers and the grasp frame.
///
/// The hand body is simulated as a kinematic body (see [`crate::run_trial`]); each finger as a
/// dynamic body on a prismatic joint driven by a motor limited to the joint's effort.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hand {
    /// The URDF's name, for messages.
    pub source_name: String,
    /// The hand link's URDF name.
    pub hand_link: String,
    /// The grasp frame in the hand frame (the grasp link's pose relative to the hand link).
    pub hand_from_grasp: Isometry3<f64>,
    /// Collision shapes of the hand link.
    pub palm: Vec<HandShape>,
    /// The two fingers, in URDF order.
    pub fingers: [Finger; 2],
}

fn primitive(source_name: &str, link: &str, g: &Geometry) -> Result<Primitive> {
    let bad = |kind| Error::UnsupportedGeometry {
        source_name: source_name.to_string(),
        link: link.to_string(),
        kind,
    };
    let p = match g {
        Geometry::Box { half_extents } => Primitive::Box {
            half_extents: *half_extents,
        },
        Geometry::Sphere { radius } => Primitive::Sphere { radius: *radius },
        Geometry::Cylinder { radius, length } => Primitive::Cylinder {
            radius: *radius,
            half_length: 0.5 * length,
        },
        Geometry::Capsule { radius, length } => Primitive::Capsule {
            radius: *radius,
            half_length: 0.5 * length,
        },
        Geometry::Mesh { .. } => return Err(bad("mesh")),
    };
    let ok = match &p {
        Primitive::Box { half_extents } => half_extents.iter().all(|h| h.is_finite() && *h > 0.0),
        Primitive::Sphere { radius } => radius.is_finite() && *radius > 0.0,
        Primitive::Cylinder {
            radius,
            half_length,
        }
        | Primitive::Capsule {
            radius,
            half_length,
        } => radius.is_finite() && *radius > 0.0 && half_length.is_finite() && *half_length >= 0.0,
    };
    if ok { Ok(p) } else { Err(bad("degenerate")) }
}

fn link_shapes(chain: &Chain, link: usize) -> Result<Vec<HandShape>> {
    let l = &chain.links()[link];
    let shapes = l
        .collisions
        .iter()
        .map(|c| {
            Ok(HandShape {
                link: l.name.clone(),
                link_from_shape: c.link_from_shape,
                primitive: primitive(chain.source_name(), &l.name, &c.geometry)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    if shapes.is_empty() {
        return Err(Error::NoCollision {
            source_name: chain.source_name().to_string(),
            link: l.name.clone(),
        });
    }
    Ok(shapes)
}

impl Hand {
    /// Reads the hand from `chain`: the collision shapes of `hand_link`, the two prismatic
    /// joints whose parent is `hand_link` (the fingers, with their links' shapes, limits and
    /// efforts), and the pose of `grasp_link`, which must move rigidly with the hand.
    pub fn from_chain(chain: &Chain, hand_link: &str, grasp_link: &str) -> Result<Hand> {
        let source_name = chain.source_name().to_string();
        let hand = chain.link_index(hand_link)?;
        let grasp = chain.link_index(grasp_link)?;
        if chain.joints_moving(grasp)? != chain.joints_moving(hand)?
            || !is_descendant(chain, grasp, hand)
        {
            return Err(Error::GraspNotOnHand {
                source_name,
                hand: hand_link.to_string(),
                grasp: grasp_link.to_string(),
            });
        }
        let q = vec![0.0; chain.dof()];
        let hand_from_grasp = chain.link_pose(&q, hand)?.inverse() * chain.link_pose(&q, grasp)?;
        let finger_joints: Vec<_> = chain
            .joints()
            .iter()
            .filter(|j| j.parent_link == hand && j.kind == JointKind::Prismatic)
            .collect();
        if finger_joints.len() != 2 {
            return Err(Error::MissingFingers {
                source_name,
                hand: hand_link.to_string(),
                found: finger_joints.len(),
            });
        }
        let make = |j: &robot_io::Joint| -> Result<Finger> {
            let lim = j.limits;
            if !(lim.lower.is_finite()
                && lim.upper.is_finite()
                && lim.upper > lim.lower
                && lim.effort.is_finite()
                && lim.effort > 0.0)
            {
                return Err(Error::BadFingerJoint {
                    source_name: source_name.clone(),
                    joint: j.name.clone(),
                    lower: lim.lower,
                    upper: lim.upper,
                    effort: lim.effort,
                });
            }
            Ok(Finger {
                joint: j.name.clone(),
                link: chain.links()[j.child_link].name.clone(),
                hand_from_joint: j.parent_from_joint,
                axis: j.axis,
                closed_m: lim.lower,
                open_m: lim.upper,
                effort_n: lim.effort,
                velocity_m_s: if lim.velocity.is_finite() && lim.velocity > 0.0 {
                    lim.velocity
                } else {
                    f64::INFINITY
                },
                shapes: link_shapes(chain, j.child_link)?,
            })
        };
        let fingers = [make(finger_joints[0])?, make(finger_joints[1])?];
        Ok(Hand {
            palm: link_shapes(chain, hand)?,
            source_name,
            hand_link: hand_link.to_string(),
            hand_from_grasp,
            fingers,
        })
    }

    /// The Franka Hand of `robot_io`'s Panda URDF (`panda_hand`, its two fingers,
    /// grasp frame `panda_grasp`).
    pub fn panda() -> Result<Hand> {
        Hand::from_chain(
            &robot_io::panda()?,
            robot_io::PANDA_HAND_LINK,
            robot_io::PANDA_GRASP_LINK,
        )
    }

    /// Distance between the fingers' joint origins' travel at the open limits: the largest
    /// opening the URDF allows (sum of both fingers' ranges), m.
    pub fn max_opening_m(&self) -> f64 {
        self.fingers.iter().map(|f| f.open_m - f.closed_m).sum()
    }

    /// Every collision shape of the hand in the world frame, with the hand's grasp frame at
    /// `world_from_grasp` and each finger at joint value `travel_m[i]`.
    pub fn world_shapes(
        &self,
        world_from_grasp: &Isometry3<f64>,
        travel_m: [f64; 2],
    ) -> Vec<(Isometry3<f64>, &HandShape)> {
        let world_from_hand = world_from_grasp * self.hand_from_grasp.inverse();
        let mut out: Vec<(Isometry3<f64>, &HandShape)> = self
            .palm
            .iter()
            .map(|s| (world_from_hand * s.link_from_shape, s))
            .collect();
        for (f, t) in self.fingers.iter().zip(travel_m) {
            let world_from_link = world_from_hand * f.hand_from_link(t);
            out.extend(
                f.shapes
                    .iter()
                    .map(|s| (world_from_link * s.link_from_shape, s)),
            );
        }
        out
    }
}

fn is_descendant(chain: &Chain, link: usize, ancestor: usize) -> bool {
    let mut cur = Some(link);
    while let Some(l) = cur {
        if l == ancestor {
            return true;
        }
        cur = chain.links()[l].parent;
    }
    false
}

/// The rotation taking the x axis onto `axis` (rapier's prismatic joints slide along their
/// frames' x axis).
pub(crate) fn x_onto(axis: &Unit<Vector3<f64>>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between_axis(&Vector3::x_axis(), axis).unwrap_or_else(|| {
        // Antiparallel: half a turn about z.
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    })
}
