//! The kinematic tree ([`Chain`]) and its construction from URDF text.
//!
//! Links are stored in a topological order (the root first, every parent before its children),
//! so forward kinematics is one pass over the links.
//! Each non-root link has exactly one parent joint; the joint of link `k` is `joints[k - 1]`.
//! The joint vector `q` holds one value per *independent* moving joint (revolute, continuous,
//! prismatic, not mimic), in the order the joints appear in the URDF file.
//! Mimic joints follow `multiplier * q[source] + offset`.
//! The tree stores only each link's parent (linear memory, even for a chain of 50 000 links);
//! the joints between a link and the root are walked on demand.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::mesh_path::resolve_mesh_reference;

/// Kind of a joint, as in URDF (floating, planar and spherical are rejected at load time).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, with limits.
    Revolute,
    /// Rotation about the axis, without limits.
    Continuous,
    /// Translation along the axis, with limits.
    Prismatic,
    /// No motion.
    Fixed,
}

/// Where a joint's value comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointValue {
    /// A fixed joint: no value.
    Fixed,
    /// An independent joint: `q[index]`.
    Independent {
        /// Index into the joint vector.
        index: usize,
    },
    /// A mimic joint: `multiplier * q[index] + offset`.
    Mimic {
        /// Index into the joint vector of the joint it follows.
        index: usize,
        /// Multiplier (URDF default 1).
        multiplier: f64,
        /// Offset in rad or m (URDF default 0).
        offset: f64,
    },
}

/// Position limits of a joint (rad for revolute, m for prismatic); `±inf` when unlimited.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
    /// Velocity bound (rad/s or m/s), `inf` when not given.
    pub velocity: f64,
    /// Effort bound (N m or N), `inf` when not given.
    pub effort: f64,
}

impl JointLimits {
    /// No bounds at all.
    pub const UNLIMITED: JointLimits = JointLimits {
        lower: f64::NEG_INFINITY,
        upper: f64::INFINITY,
        velocity: f64::INFINITY,
        effort: f64::INFINITY,
    };
}

/// One joint of the tree.
#[derive(Clone, Debug)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// Kind.
    pub kind: JointKind,
    /// Index of the parent link.
    pub parent_link: usize,
    /// Index of the child link.
    pub child_link: usize,
    /// The joint frame in the parent link frame (URDF `<origin>`).
    pub parent_from_joint: Isometry3<f64>,
    /// Unit axis in the joint frame (URDF `<axis>`, default +x).
    pub axis: Unit<Vector3<f64>>,
    /// Position limits ([`JointLimits::UNLIMITED`] for continuous and fixed joints).
    pub limits: JointLimits,
    /// Where the joint's value comes from.
    pub value: JointValue,
}

impl Joint {
    /// The joint's value for the joint vector `q` (0 for fixed joints).
    #[inline]
    pub fn value_of(&self, q: &[f64]) -> f64 {
        match self.value {
            JointValue::Fixed => 0.0,
            JointValue::Independent { index } => q[index],
            JointValue::Mimic {
                index,
                multiplier,
                offset,
            } => multiplier * q[index] + offset,
        }
    }

    /// The motion of the child frame in the joint frame for a joint value `v` (rad or m).
    #[inline]
    pub fn motion(&self, v: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&self.axis, v),
            ),
            JointKind::Prismatic => Isometry3::from_parts(
                Translation3::from(self.axis.into_inner() * v),
                UnitQuaternion::identity(),
            ),
            JointKind::Fixed => Isometry3::identity(),
        }
    }
}

/// Collision or visual geometry, in metres.
#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    /// A box centred on its frame.
    Box {
        /// Half of the URDF `size`.
        half_extents: Vector3<f64>,
    },
    /// A cylinder along its frame's z axis.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Full length along z.
        length: f64,
    },
    /// A capsule along its frame's z axis.
    Capsule {
        /// Radius.
        radius: f64,
        /// Length of the cylindrical part along z.
        length: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A mesh file.
    Mesh {
        /// The reference as written in the URDF (`package://…`, relative or absolute).
        reference: String,
        /// The resolved, canonical path under the caller's root, once
        /// [`Chain::resolve_meshes`] (or [`load_urdf`] with a root) has run.
        path: Option<PathBuf>,
        /// Per-axis scale.
        scale: Vector3<f64>,
    },
}

/// A collision shape of a link.
#[derive(Clone, Debug, PartialEq)]
pub struct CollisionShape {
    /// The shape's frame in the link frame (URDF `<origin>`).
    pub link_from_shape: Isometry3<f64>,
    /// The shape.
    pub geometry: Geometry,
}

/// One link of the tree.
#[derive(Clone, Debug)]
pub struct Link {
    /// URDF name.
    pub name: String,
    /// Index of the parent link (`None` for the root).
    pub parent: Option<usize>,
    /// Index into [`Chain::joints`] of the joint whose child this is (`None` for the root).
    pub parent_joint: Option<usize>,
    /// Collision shapes.
    pub collisions: Vec<CollisionShape>,
}

/// A collision mesh of a link, loaded by [`Chain::collision_meshes`].
#[derive(Clone, Debug)]
pub struct LinkMesh {
    /// Index of the link.
    pub link: usize,
    /// The mesh frame in the link frame.
    pub link_from_shape: Isometry3<f64>,
    /// The mesh (scaled, in metres if the file is).
    pub mesh: sdf_data::TriangleMesh,
}

/// A robot's kinematic tree, loaded from URDF.
///
/// The principal type of this crate: forward kinematics ([`Chain::forward_kinematics`]),
/// Jacobians ([`Chain::jacobian`]) and inverse kinematics ([`crate::ik`]) all take a `Chain`.
#[derive(Clone, Debug)]
pub struct Chain {
    pub(crate) name: String,
    pub(crate) source_name: String,
    /// Topological order: root first, parents before children.
    pub(crate) links: Vec<Link>,
    /// `joints[k - 1]` is the parent joint of `links[k]`.
    pub(crate) joints: Vec<Joint>,
    /// For each joint-vector index, the index into `joints` of that independent joint.
    pub(crate) independent: Vec<usize>,
    pub(crate) link_by_name: HashMap<String, usize>,
}

impl Chain {
    /// Robot name from the URDF.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// File name (or given name) the chain was loaded from.
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    /// Links in topological order (index 0 is the root, the base frame of all poses).
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// Joints; `joints()[k - 1]` is the parent joint of `links()[k]`.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Number of links.
    pub fn num_links(&self) -> usize {
        self.links.len()
    }

    /// Length of the joint vector (independent moving joints).
    pub fn dof(&self) -> usize {
        self.independent.len()
    }

    /// The independent joints in joint-vector order.
    pub fn independent_joints(&self) -> impl ExactSizeIterator<Item = &Joint> + '_ {
        self.independent.iter().map(|&j| &self.joints[j])
    }

    /// Names of the joint-vector entries, in order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.independent_joints().map(|j| j.name.as_str()).collect()
    }

    /// Names of the links, in topological order.
    pub fn link_names(&self) -> Vec<&str> {
        self.links.iter().map(|l| l.name.as_str()).collect()
    }

    /// Name of the root link (the base frame).
    pub fn root_name(&self) -> &str {
        &self.links[0].name
    }

    /// Index of the link called `name`.
    pub fn link_index(&self, name: &str) -> Result<usize> {
        self.link_by_name
            .get(name)
            .copied()
            .ok_or_else(|| Error::UnknownLink {
                robot: self.name.clone(),
                name: name.to_string(),
            })
    }

    /// Joint-vector index of the independent joint called `name`.
    pub fn joint_index(&self, name: &str) -> Result<usize> {
        self.independent
            .iter()
            .position(|&j| self.joints[j].name == name)
            .ok_or_else(|| Error::UnknownJoint {
                robot: self.name.clone(),
                what: "independent",
                name: name.to_string(),
            })
    }

    /// Limits of each joint-vector entry.
    pub fn limits(&self) -> Vec<JointLimits> {
        self.independent_joints().map(|j| j.limits).collect()
    }

    /// Joint-vector indices whose joints move `link` (directly or through a mimic joint).
    pub fn joints_moving(&self, link: usize) -> Result<Vec<usize>> {
        self.check_link(link)?;
        let mut out: Vec<usize> = self
            .parent_joints(link)
            .filter_map(|j| match self.joints[j].value {
                JointValue::Fixed => None,
                JointValue::Independent { index } | JointValue::Mimic { index, .. } => Some(index),
            })
            .collect();
        out.sort_unstable();
        out.dedup();
        Ok(out)
    }

    /// A copy in which the named independent joints are fixed at the given values
    /// (rad or m); their mimic followers are fixed too, and the joint vector shrinks accordingly.
    ///
    /// For example, `panda().freeze(&[("panda_finger_joint1", 0.04)])` is the 7-joint arm with
    /// an open hand.
    pub fn freeze(&self, values: &[(&str, f64)]) -> Result<Chain> {
        let mut frozen = vec![None; self.dof()];
        for &(name, v) in values {
            let i = self.joint_index(name)?;
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    what: "frozen joint value",
                    index: i,
                });
            }
            frozen[i] = Some(v);
        }
        let mut new_index = vec![usize::MAX; self.dof()];
        let mut independent = Vec::new();
        for (i, f) in frozen.iter().enumerate() {
            if f.is_none() {
                new_index[i] = independent.len();
                independent.push(self.independent[i]);
            }
        }
        let mut chain = self.clone();
        for joint in &mut chain.joints {
            let (index, multiplier, offset) = match joint.value {
                JointValue::Fixed => continue,
                JointValue::Independent { index } => (index, 1.0, 0.0),
                JointValue::Mimic {
                    index,
                    multiplier,
                    offset,
                } => (index, multiplier, offset),
            };
            match frozen[index] {
                Some(v) => {
                    let motion = joint.motion(multiplier * v + offset);
                    joint.parent_from_joint *= motion;
                    joint.kind = JointKind::Fixed;
                    joint.value = JointValue::Fixed;
                    joint.limits = JointLimits::UNLIMITED;
                }
                None => {
                    let index = new_index[index];
                    joint.value = match joint.value {
                        JointValue::Mimic { .. } => JointValue::Mimic {
                            index,
                            multiplier,
                            offset,
                        },
                        _ => JointValue::Independent { index },
                    };
                }
            }
        }
        chain.independent = independent;
        Ok(chain)
    }

    /// Resolves every mesh reference against `root` (see [`resolve_mesh_reference`]),
    /// refusing references that leave it.
    pub fn resolve_meshes(&mut self, root: &Path) -> Result<()> {
        for link in &mut self.links {
            for shape in &mut link.collisions {
                if let Geometry::Mesh {
                    reference, path, ..
                } = &mut shape.geometry
                {
                    *path = Some(resolve_mesh_reference(reference, root, &link.name)?);
                }
            }
        }
        Ok(())
    }

    /// Loads every collision mesh (after [`Chain::resolve_meshes`]) through the workspace's
    /// mesh loader (`sdf_data::read_mesh`), scaled by the URDF `scale`, in its shape frame.
    pub fn collision_meshes(&self) -> Result<Vec<LinkMesh>> {
        let mut out = Vec::new();
        for (k, link) in self.links.iter().enumerate() {
            for shape in &link.collisions {
                if let Geometry::Mesh {
                    reference,
                    path,
                    scale,
                } = &shape.geometry
                {
                    let Some(path) = path else {
                        return Err(Error::MeshNotFound {
                            link: link.name.clone(),
                            reference: reference.clone(),
                            tried: PathBuf::from("(meshes not resolved: no root directory given)"),
                        });
                    };
                    let mut mesh = sdf_data::read_mesh(path).map_err(|e| Error::MeshLoad {
                        path: path.clone(),
                        message: e.to_string(),
                    })?;
                    for v in &mut mesh.vertices {
                        v.coords.component_mul_assign(scale);
                    }
                    out.push(LinkMesh {
                        link: k,
                        link_from_shape: shape.link_from_shape,
                        mesh,
                    });
                }
            }
        }
        Ok(out)
    }

    /// The joints between `link` and the root (indices into [`Chain::joints`]), from `link`'s
    /// own parent joint up to the root's child: the tree stores only parent indices, so every
    /// walk is computed on demand and the chain's memory is linear in its number of links.
    pub(crate) fn parent_joints(&self, link: usize) -> impl Iterator<Item = usize> + '_ {
        // Link k's parent joint is joints[k - 1], and parents come before children.
        let mut k = link;
        std::iter::from_fn(move || {
            let j = k.checked_sub(1)?;
            k = self.joints[j].parent_link;
            Some(j)
        })
    }

    /// An estimate of the heap memory the chain holds (bytes): the link, joint and name
    /// tables. It grows linearly with the number of links (a budget that callers and tests can
    /// check; a tree that stored each link's ancestor list would grow quadratically).
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        let links: usize = self
            .links
            .iter()
            .map(|l| {
                l.name.capacity()
                    + l.collisions.capacity() * size_of::<CollisionShape>()
                    + l.collisions
                        .iter()
                        .map(|c| match &c.geometry {
                            Geometry::Mesh {
                                reference, path, ..
                            } => {
                                reference.capacity()
                                    + path.as_ref().map_or(0, |p| p.as_os_str().len())
                            }
                            _ => 0,
                        })
                        .sum::<usize>()
            })
            .sum();
        let joints: usize = self.joints.iter().map(|j| j.name.capacity()).sum();
        // A hash map holds at least one key, one value and one control byte per entry.
        let by_name: usize = self
            .link_by_name
            .keys()
            .map(String::capacity)
            .sum::<usize>()
            + self.link_by_name.capacity() * (size_of::<String>() + size_of::<usize>() + 1);
        self.name.capacity()
            + self.source_name.capacity()
            + self.links.capacity() * size_of::<Link>()
            + links
            + self.joints.capacity() * size_of::<Joint>()
            + joints
            + self.independent.capacity() * size_of::<usize>()
            + by_name
    }

    pub(crate) fn check_link(&self, link: usize) -> Result<()> {
        if link < self.links.len() {
            Ok(())
        } else {
            Err(Error::LinkIndex {
                index: link,
                count: self.links.len(),
            })
        }
    }

    pub(crate) fn check_q(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(Error::Length {
                what: "joint vector",
                got: q.len(),
                expected: self.dof(),
            });
        }
        if let Some(index) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "joint vector",
                index,
            });
        }
        Ok(())
    }

    /// Parses URDF text; `source_name` (usually the file name) appears in error messages.
    /// Mesh references are kept unresolved (see [`Chain::resolve_meshes`]).
    pub fn from_urdf_str(text: &str, source_name: &str) -> Result<Chain> {
        check_numbers(text, source_name)?;
        let robot = urdf_rs::read_from_string(text).map_err(|e| Error::UrdfSyntax {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        build(&robot, source_name)
    }
}

/// Largest URDF file [`load_urdf`] reads (256 MiB; a 50 000-link chain is about 15 MB).
pub const MAX_URDF_BYTES: u64 = 256 << 20;

/// Reads a URDF file (at most [`MAX_URDF_BYTES`]); with `mesh_root`, every mesh reference is
/// resolved under it (and a reference that escapes it, or that is not a regular file, is an
/// error).
pub fn load_urdf(path: &Path, mesh_root: Option<&Path>) -> Result<Chain> {
    let bytes = crate::files::read_limited(path, MAX_URDF_BYTES)?;
    let text = String::from_utf8(bytes).map_err(|e| Error::UrdfSyntax {
        source_name: path.display().to_string(),
        message: format!("not utf-8: {e}"),
    })?;
    let mut chain = Chain::from_urdf_str(&text, &path.display().to_string())?;
    if let Some(root) = mesh_root {
        chain.resolve_meshes(root)?;
    }
    Ok(chain)
}

/// Numeric attributes of URDF; each must hold finite numbers only.
const NUMERIC_ATTRIBUTES: &[&str] = &[
    "xyz",
    "rpy",
    "size",
    "scale",
    "radius",
    "length",
    "lower",
    "upper",
    "effort",
    "velocity",
    "acceleration",
    "deceleration",
    "jerk",
    "multiplier",
    "offset",
    "value",
    "ixx",
    "ixy",
    "ixz",
    "iyy",
    "iyz",
    "izz",
    "damping",
    "friction",
];

/// urdf-rs accepts `nan` and silently drops tokens that are not numbers from vectors
/// (`"1 x 2 3"` reads as three numbers), so the numbers are checked here first, with lines.
fn check_numbers(text: &str, source_name: &str) -> Result<()> {
    // Blank out comments, keeping newlines so that line numbers stay right.
    let mut clean = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("<!--") {
        clean.push_str(&rest[..start]);
        let after = &rest[start..];
        let end = after.find("-->").map(|e| e + 3).unwrap_or(after.len());
        clean.extend(
            after[..end]
                .chars()
                .map(|c| if c == '\n' { '\n' } else { ' ' }),
        );
        rest = &after[end..];
    }
    clean.push_str(rest);

    for (line_no, line) in clean.lines().enumerate() {
        let bytes = line.as_bytes();
        for attribute in NUMERIC_ATTRIBUTES {
            let mut from = 0;
            while let Some(pos) = line[from..].find(attribute) {
                let start = from + pos;
                from = start + attribute.len();
                let before_ok = start > 0 && bytes[start - 1].is_ascii_whitespace();
                let mut k = from;
                while k < bytes.len() && bytes[k].is_ascii_whitespace() {
                    k += 1;
                }
                if !before_ok || k >= bytes.len() || bytes[k] != b'=' {
                    continue;
                }
                k += 1;
                while k < bytes.len() && bytes[k].is_ascii_whitespace() {
                    k += 1;
                }
                if k >= bytes.len() || (bytes[k] != b'"' && bytes[k] != b'\'') {
                    continue;
                }
                let quote = bytes[k] as char;
                let value_start = k + 1;
                let Some(len) = line[value_start..].find(quote) else {
                    continue;
                };
                let value = &line[value_start..value_start + len];
                for token in value.split_whitespace() {
                    let ok = token.parse::<f64>().map(f64::is_finite).unwrap_or(false);
                    if !ok {
                        return Err(Error::BadNumber {
                            source_name: source_name.to_string(),
                            line: line_no + 1,
                            attribute: attribute.to_string(),
                            value: value.to_string(),
                        });
                    }
                }
            }
        }
    }
    Ok(())
}

fn pose_to_isometry(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [roll, pitch, yaw] = pose.rpy.0;
    // URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll), which is nalgebra's euler-angle convention.
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

fn convert_geometry(g: &urdf_rs::Geometry) -> Geometry {
    match g {
        urdf_rs::Geometry::Box { size } => Geometry::Box {
            half_extents: Vector3::new(size[0], size[1], size[2]) * 0.5,
        },
        urdf_rs::Geometry::Cylinder { radius, length } => Geometry::Cylinder {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Capsule { radius, length } => Geometry::Capsule {
            radius: *radius,
            length: *length,
        },
        urdf_rs::Geometry::Sphere { radius } => Geometry::Sphere { radius: *radius },
        urdf_rs::Geometry::Mesh { filename, scale } => Geometry::Mesh {
            reference: filename.clone(),
            path: None,
            scale: scale
                .map(|s| Vector3::new(s[0], s[1], s[2]))
                .unwrap_or(Vector3::new(1.0, 1.0, 1.0)),
        },
    }
}

/// The links' and joints' file indices by name, checked to be unique.
struct Names<'a> {
    link: HashMap<&'a str, usize>,
    joint: HashMap<&'a str, usize>,
}

fn unique_names<'a>(robot: &'a urdf_rs::Robot, source_name: &str) -> Result<Names<'a>> {
    let duplicate = |kind, name: &str| Error::DuplicateName {
        source_name: source_name.to_string(),
        kind,
        name: name.to_string(),
    };
    let mut link = HashMap::with_capacity(robot.links.len());
    for (i, l) in robot.links.iter().enumerate() {
        if link.insert(l.name.as_str(), i).is_some() {
            return Err(duplicate("link", &l.name));
        }
    }
    let mut joint = HashMap::with_capacity(robot.joints.len());
    for (i, j) in robot.joints.iter().enumerate() {
        if joint.insert(j.name.as_str(), i).is_some() {
            return Err(duplicate("joint", &j.name));
        }
    }
    Ok(Names { link, joint })
}

/// The tree's shape in file indices: each link's parent joint and the topological order.
struct Topology {
    /// For each file link, the file index of its parent joint (`None` for the root).
    parent_joint_of: Vec<Option<usize>>,
    /// File link indices in depth-first pre-order from the root, children in file order.
    order: Vec<usize>,
    /// For each file link, its index in `order`.
    new_link: Vec<usize>,
}

/// Checks that parent and child links exist, that each link has at most one parent joint,
/// that the joint types are supported, and that there is one root from which every link is
/// reachable; orders the links depth-first.
fn topology(robot: &urdf_rs::Robot, names: &Names<'_>, source_name: &str) -> Result<Topology> {
    let src = || source_name.to_string();
    let n = robot.links.len();
    let mut parent_joint_of: Vec<Option<usize>> = vec![None; n];
    let mut children_of: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (ji, j) in robot.joints.iter().enumerate() {
        if let ref other @ (urdf_rs::JointType::Floating
        | urdf_rs::JointType::Planar
        | urdf_rs::JointType::Spherical) = j.joint_type
        {
            return Err(Error::UnsupportedJoint {
                source_name: src(),
                joint: j.name.clone(),
                kind: format!("{other:?}").to_lowercase(),
            });
        }
        let lookup = |name: &str, role: &'static str| {
            names
                .link
                .get(name)
                .copied()
                .ok_or_else(|| Error::UnknownLinkInJoint {
                    source_name: src(),
                    joint: j.name.clone(),
                    role,
                    link: name.to_string(),
                })
        };
        let parent = lookup(&j.parent.link, "parent")?;
        let child = lookup(&j.child.link, "child")?;
        if let Some(first) = parent_joint_of[child] {
            return Err(Error::TwoParents {
                source_name: src(),
                link: j.child.link.clone(),
                first: robot.joints[first].name.clone(),
                second: j.name.clone(),
            });
        }
        parent_joint_of[child] = Some(ji);
        children_of[parent].push(child);
    }
    let roots: Vec<usize> = (0..n).filter(|&i| parent_joint_of[i].is_none()).collect();
    if roots.is_empty() {
        return Err(Error::Cycle {
            source_name: src(),
            link: robot.links[0].name.clone(),
        });
    }
    if roots.len() > 1 {
        return Err(Error::MultipleRoots {
            source_name: src(),
            roots: roots.iter().map(|&i| robot.links[i].name.clone()).collect(),
        });
    }
    // Depth-first pre-order with an explicit stack (no recursion: a chain may be very deep).
    let mut order: Vec<usize> = Vec::with_capacity(n);
    let mut stack = vec![roots[0]];
    while let Some(l) = stack.pop() {
        order.push(l);
        stack.extend(children_of[l].iter().rev());
    }
    let mut new_link = vec![usize::MAX; n];
    for (k, &l) in order.iter().enumerate() {
        new_link[l] = k;
    }
    if let Some(unreached) = new_link.iter().position(|&k| k == usize::MAX) {
        return Err(Error::Cycle {
            source_name: src(),
            link: robot.links[unreached].name.clone(),
        });
    }
    Ok(Topology {
        parent_joint_of,
        order,
        new_link,
    })
}

/// For each file joint, its joint-vector index if it is independent (moving, not mimic);
/// independent joints are numbered in file order.
fn independent_file_joints(robot: &urdf_rs::Robot) -> Vec<Option<usize>> {
    let mut next = 0;
    robot
        .joints
        .iter()
        .map(|j| {
            let moving = !matches!(j.joint_type, urdf_rs::JointType::Fixed);
            (moving && j.mimic.is_none()).then(|| {
                next += 1;
                next - 1
            })
        })
        .collect()
}

fn joint_kind(j: &urdf_rs::Joint) -> JointKind {
    match j.joint_type {
        urdf_rs::JointType::Revolute => JointKind::Revolute,
        urdf_rs::JointType::Continuous => JointKind::Continuous,
        urdf_rs::JointType::Prismatic => JointKind::Prismatic,
        _ => JointKind::Fixed,
    }
}

fn joint_limits(j: &urdf_rs::Joint, kind: JointKind, source_name: &str) -> Result<JointLimits> {
    let pos_or_inf = |v: f64| if v > 0.0 { v } else { f64::INFINITY };
    Ok(match kind {
        JointKind::Revolute | JointKind::Prismatic => {
            let (lower, upper) = (j.limit.lower, j.limit.upper);
            // urdf-rs fills a missing <limit> with zeros; `velocity` is required inside
            // <limit>, so all three zero means the element is absent (required by URDF).
            if lower == 0.0 && upper == 0.0 && j.limit.velocity == 0.0 {
                return Err(Error::MissingLimit {
                    source_name: source_name.to_string(),
                    joint: j.name.clone(),
                });
            }
            if lower > upper {
                return Err(Error::BadLimits {
                    source_name: source_name.to_string(),
                    joint: j.name.clone(),
                    lower,
                    upper,
                });
            }
            JointLimits {
                lower,
                upper,
                velocity: pos_or_inf(j.limit.velocity),
                effort: pos_or_inf(j.limit.effort),
            }
        }
        JointKind::Continuous => JointLimits {
            velocity: pos_or_inf(j.limit.velocity),
            ..JointLimits::UNLIMITED
        },
        JointKind::Fixed => JointLimits::UNLIMITED,
    })
}

fn joint_value(
    robot: &urdf_rs::Robot,
    ji: usize,
    kind: JointKind,
    names: &Names<'_>,
    dof_of_file_joint: &[Option<usize>],
    source_name: &str,
) -> Result<JointValue> {
    let j = &robot.joints[ji];
    Ok(match (&j.mimic, kind) {
        (_, JointKind::Fixed) => JointValue::Fixed,
        (None, _) => JointValue::Independent {
            index: dof_of_file_joint[ji].expect("moving non-mimic joints have an index"),
        },
        (Some(m), _) => {
            let bad = |reason| Error::BadMimic {
                source_name: source_name.to_string(),
                joint: j.name.clone(),
                target: m.joint.clone(),
                reason,
            };
            let target = *names
                .joint
                .get(m.joint.as_str())
                .ok_or_else(|| bad("no such joint"))?;
            let tj = &robot.joints[target];
            if matches!(tj.joint_type, urdf_rs::JointType::Fixed) {
                return Err(bad("it is a fixed joint"));
            }
            if tj.mimic.is_some() {
                return Err(bad("it is itself a mimic joint"));
            }
            JointValue::Mimic {
                index: dof_of_file_joint[target].expect("independent"),
                multiplier: m.multiplier.unwrap_or(1.0),
                offset: m.offset.unwrap_or(0.0),
            }
        }
    })
}

/// Converts file joint `ji` (the parent joint of the link at `new_link[child]`).
fn convert_joint(
    robot: &urdf_rs::Robot,
    ji: usize,
    names: &Names<'_>,
    tree: &Topology,
    dof_of_file_joint: &[Option<usize>],
    source_name: &str,
) -> Result<Joint> {
    let j = &robot.joints[ji];
    let kind = joint_kind(j);
    let axis_raw = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
    let axis = if kind == JointKind::Fixed && axis_raw.norm() == 0.0 {
        Vector3::x_axis()
    } else {
        Unit::try_new(axis_raw, 1e-12).ok_or_else(|| Error::ZeroAxis {
            source_name: source_name.to_string(),
            joint: j.name.clone(),
        })?
    };
    Ok(Joint {
        name: j.name.clone(),
        kind,
        parent_link: tree.new_link[names.link[j.parent.link.as_str()]],
        child_link: tree.new_link[names.link[j.child.link.as_str()]],
        parent_from_joint: pose_to_isometry(&j.origin),
        axis,
        limits: joint_limits(j, kind, source_name)?,
        value: joint_value(robot, ji, kind, names, dof_of_file_joint, source_name)?,
    })
}

fn build(robot: &urdf_rs::Robot, source_name: &str) -> Result<Chain> {
    if robot.links.is_empty() {
        return Err(Error::NoLinks {
            source_name: source_name.to_string(),
        });
    }
    let names = unique_names(robot, source_name)?;
    let tree = topology(robot, &names, source_name)?;
    let dof_of_file_joint = independent_file_joints(robot);
    // Joints in link order: joints[k - 1] is the parent joint of link k.
    let mut joints = Vec::with_capacity(tree.order.len() - 1);
    let mut new_joint_of_file = vec![usize::MAX; robot.joints.len()];
    for &l in &tree.order[1..] {
        let ji = tree.parent_joint_of[l].expect("non-root links have a parent joint");
        new_joint_of_file[ji] = joints.len();
        joints.push(convert_joint(
            robot,
            ji,
            &names,
            &tree,
            &dof_of_file_joint,
            source_name,
        )?);
    }
    // Independent joints in file order, as indices into `joints`.
    let independent: Vec<usize> = dof_of_file_joint
        .iter()
        .enumerate()
        .filter(|(_, d)| d.is_some())
        .map(|(ji, _)| new_joint_of_file[ji])
        .collect();
    let links: Vec<Link> = tree
        .order
        .iter()
        .enumerate()
        .map(|(k, &l)| {
            let ul = &robot.links[l];
            Link {
                name: ul.name.clone(),
                parent: (k > 0).then(|| joints[k - 1].parent_link),
                parent_joint: k.checked_sub(1),
                collisions: ul
                    .collision
                    .iter()
                    .map(|c| CollisionShape {
                        link_from_shape: pose_to_isometry(&c.origin),
                        geometry: convert_geometry(&c.geometry),
                    })
                    .collect(),
            }
        })
        .collect();
    let link_by_name = links
        .iter()
        .enumerate()
        .map(|(k, l)| (l.name.clone(), k))
        .collect();
    Ok(Chain {
        name: robot.name.clone(),
        source_name: source_name.to_string(),
        links,
        joints,
        independent,
        link_by_name,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn number_scan_reports_line_and_ignores_comments() {
        let text = "<robot name=\"r\">\n<!-- <origin xyz=\"nan 0 0\"/> -->\n<link name=\"a\"/>\n<origin xyz=\"1 x 2\"/>\n</robot>";
        match check_numbers(text, "t.urdf") {
            Err(Error::BadNumber {
                line, attribute, ..
            }) => {
                assert_eq!(line, 4);
                assert_eq!(attribute, "xyz");
            }
            other => panic!("expected BadNumber, got {other:?}"),
        }
    }
}
