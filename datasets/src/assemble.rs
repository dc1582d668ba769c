//! From decoded messages to an [`Episode`]: which topic feeds what, time order, one frame per
//! stamp, the calibration applied to the points, truth looked up by frame names, twists brought
//! into the camera frame. Every rule here is written down in `docs/log-format.md`.

use std::collections::BTreeMap;

use pbvs_core::{LedPoint, LedTarget, Observation, Timestamp, Twist};

use crate::calibration::CameraCalibration;
use crate::episode::{Episode, LoggedCalibration, ReadWarning, TopicInfo, TopicMap, TwistAction};
use crate::ingest::{Kind, Role};
use crate::item::Item;
use crate::ros2::types::Ros2Channel;
use crate::tf::TransformTree;
use crate::{DatasetError, schema, topics};

/// A pbvs JSON message's `timestamp` may differ from its `log_time` by this much (1 ms) before
/// the reader warns.
pub const STAMP_TOLERANCE_NS: u64 = 1_000_000;

/// One decoded message.
#[derive(Debug)]
pub(crate) struct Event {
    pub log_time: u64,
    /// The message's own time (`timestamp`, `header.stamp`), `None` if it has none or it is 0.
    pub stamp: Option<u64>,
    pub item: Item,
}

/// One topic, as read.
pub(crate) struct Channel {
    pub topic: String,
    pub info: TopicInfo,
    pub kind: Option<Kind>,
    /// A pbvs topic under its own schema: any message that breaks it fails the log.
    pub strict: bool,
    pub ros2: Option<Ros2Channel>,
    /// Why the channel's schema cannot be used (nothing on it is decoded).
    pub problem: Option<(usize, String)>,
    /// Messages that could not be decoded, each skipped: how many, and the first's index and
    /// reason.
    pub skipped: usize,
    /// The first skipped message.
    pub first_skipped: Option<(usize, String)>,
    pub events: Vec<Event>,
    /// The first message's frame id (LED topics).
    pub frame_id: Option<String>,
}

/// Default topic names by role, in order of preference (before a unique channel of the role's
/// types is taken; truth and estimates are never guessed).
fn defaults(role: Role) -> &'static [&'static str] {
    match role {
        Role::Leds => &[topics::LEDS, "/leds", "/camera/leds/detections", "/detections"],
        Role::Calibration => &[topics::CALIBRATION, "/camera/camera_info", "/camera_info"],
        Role::Target => &[topics::TARGET],
        Role::Twist => &[topics::TWIST],
        Role::Truth => &[topics::TRUTH],
        Role::Transforms => &["/tf", "/tf_static"],
        Role::Estimate => &[topics::ESTIMATE],
        Role::Image => &[
            topics::IMAGE,
            topics::IMAGE_COMPRESSED,
            "/camera/image_raw",
            "/camera/image_raw/compressed",
            "/image_raw",
            "/image_raw/compressed",
        ],
    }
}

fn mapping_error(role: Role, topic: &str, message: String) -> DatasetError {
    DatasetError::Mapping { role, topic: topic.to_owned(), message }
}

/// The channel(s) feeding `role`.
fn select(
    role: Role,
    map: &TopicMap,
    channels: &[Channel],
    warnings: &mut Vec<ReadWarning>,
) -> Result<Vec<usize>, DatasetError> {
    let fits = |c: &Channel| c.kind.and_then(Kind::role) == Some(role);
    let by_name = |name: &str| channels.iter().position(|c| c.topic == name);
    let mapped: Vec<String> = match role {
        Role::Transforms => map.tf.clone().unwrap_or_default(),
        _ => map.topic(role).map(|t| vec![t.to_owned()]).unwrap_or_default(),
    };
    if !mapped.is_empty() {
        let mut out = Vec::new();
        for topic in &mapped {
            let i = by_name(topic)
                .ok_or_else(|| mapping_error(role, topic, "the log has no such topic".into()))?;
            if !fits(&channels[i]) {
                return Err(mapping_error(
                    role,
                    topic,
                    format!(
                        "its type {} ({}) cannot feed the {role}",
                        channels[i].info.schema, channels[i].info.message_encoding
                    ),
                ));
            }
            out.push(i);
        }
        return Ok(out);
    }
    if role == Role::Transforms {
        return Ok((0..channels.len()).filter(|&i| fits(&channels[i])).collect());
    }
    if let Some(i) = defaults(role).iter().filter_map(|n| by_name(n)).find(|&i| fits(&channels[i])) {
        return Ok(vec![i]);
    }
    if matches!(role, Role::Truth | Role::Estimate) {
        return Ok(Vec::new());
    }
    let candidates: Vec<usize> = (0..channels.len()).filter(|&i| fits(&channels[i])).collect();
    match candidates.len() {
        0 => Ok(Vec::new()),
        1 => Ok(candidates),
        _ => {
            let names = candidates.iter().map(|&i| channels[i].topic.clone()).collect();
            warnings.push(ReadWarning::Ambiguous { role, candidates: names });
            Ok(Vec::new())
        }
    }
}

/// Each event's frame time: `log_time` for pbvs JSON (its `timestamp` checked against it),
/// `header.stamp` for ROS 2 (its `log_time` is when the recorder received it), `log_time` where
/// the stamp is unset.
fn frame_times(c: &Channel, warnings: &mut Vec<ReadWarning>) -> Vec<u64> {
    let json = matches!(c.kind, Some(Kind::Json(_)));
    let (mut mismatched, mut max_ns, mut unset) = (0, 0u64, 0);
    let times = c
        .events
        .iter()
        .map(|e| {
            if json {
                if let Some(s) = e.stamp {
                    let d = s.abs_diff(e.log_time);
                    if d > STAMP_TOLERANCE_NS {
                        mismatched += 1;
                        max_ns = max_ns.max(d);
                    }
                }
                e.log_time
            } else {
                e.stamp.unwrap_or_else(|| {
                    // A zero stamp at log_time 0 agrees with it (a log that starts at 0).
                    unset += usize::from(
                        e.log_time != 0 && !matches!(e.item, Item::Transforms(_) | Item::Target(_)),
                    );
                    e.log_time
                })
            }
        })
        .collect();
    if mismatched > 0 {
        warnings.push(ReadWarning::StampMismatch { topic: c.topic.clone(), count: mismatched, max_ns });
    }
    if unset > 0 {
        warnings.push(ReadWarning::UnsetStamps { topic: c.topic.clone(), count: unset });
    }
    times
}

/// The order of events by time (stable: file order among equal times), and how many came
/// earlier than one before them in the file.
fn time_order(times: &[u64]) -> (Vec<usize>, usize) {
    let mut late = 0;
    let mut latest = 0;
    for &t in times {
        if t < latest {
            late += 1;
        }
        latest = latest.max(t);
    }
    let mut order: Vec<usize> = (0..times.len()).collect();
    if late > 0 {
        order.sort_by_key(|&i| times[i]);
    }
    (order, late)
}

/// Time-ordered `(time, item)` of a channel, with the out-of-order warning.
fn ordered(c: &mut Channel, warnings: &mut Vec<ReadWarning>) -> Vec<(u64, Item)> {
    let times = frame_times(c, warnings);
    let (order, late) = time_order(&times);
    if late > 0 {
        warnings.push(ReadWarning::OutOfOrder { topic: c.topic.clone(), count: late });
    }
    let mut items: Vec<Option<Item>> =
        std::mem::take(&mut c.events).into_iter().map(|e| Some(e.item)).collect();
    order.into_iter().map(|i| (times[i], items[i].take().expect("each index once"))).collect()
}

pub(crate) fn assemble(
    mut channels: Vec<Channel>,
    map: &TopicMap,
    mut episode: Episode,
) -> Result<Episode, DatasetError> {
    let truncated = episode.truncated.is_some();
    let mut warnings = Vec::new();
    for c in &channels {
        if let (true, Some((index, message))) = (c.strict, &c.problem) {
            return Err(DatasetError::Schema {
                topic: c.topic.clone(),
                index: *index,
                message: message.clone(),
            });
        }
    }
    let mut selected: BTreeMap<Role, Vec<usize>> = BTreeMap::new();
    for role in Role::ALL {
        let chosen = select(role, map, &channels, &mut warnings)?;
        for &i in &chosen {
            let c = &channels[i];
            if let Some((index, message)) = &c.problem {
                return Err(DatasetError::Schema {
                    topic: c.topic.clone(),
                    index: *index,
                    message: message.clone(),
                });
            }
            // A used topic none of whose messages decodes is refused as a broken schema is.
            if let (true, Some((index, message))) = (c.skipped == c.info.count, &c.first_skipped) {
                return Err(DatasetError::Schema {
                    topic: c.topic.clone(),
                    index: *index,
                    message: format!("no message on the topic decodes; the first: {message}"),
                });
            }
            channels[i].info.role = Some(role);
        }
        selected.insert(role, chosen);
    }
    for c in &mut channels {
        // A bad message is skipped and counted; the rest of its topic is read. An unused topic
        // none of whose messages decodes is noted as undecoded below.
        let all_bad = c.skipped == c.info.count && c.info.role.is_none();
        if let (false, Some((index, message))) = (all_bad, &c.first_skipped) {
            warnings.push(ReadWarning::Skipped {
                topic: c.topic.clone(),
                count: c.skipped,
                of: c.info.count,
                index: *index,
                message: message.clone(),
            });
        }
        if all_bad && c.problem.is_none() {
            c.problem = c.first_skipped.clone();
        }
        if c.info.role.is_none() {
            c.info.note = Some(match (&c.problem, c.kind) {
                (Some((index, message)), _) => {
                    warnings.push(ReadWarning::Undecoded {
                        topic: c.topic.clone(),
                        index: *index,
                        message: message.clone(),
                    });
                    format!("not decoded: message {index}: {message}")
                }
                (None, None) => c.info.note.clone().unwrap_or_else(|| "not a type pbvs reads".into()),
                (None, Some(k)) if k.role().is_none() => "for viewers: checked, not used".into(),
                (None, Some(k)) => {
                    format!("not used: another topic feeds the {}", k.role().expect("checked"))
                }
            });
        }
    }
    let one = |role: Role| selected[&role].first().copied();

    // Camera images, one per stamp (the first kept).
    if let Some(ii) = one(Role::Image) {
        let mut repeated = 0;
        for (t, item) in ordered(&mut channels[ii], &mut warnings) {
            let Item::Image { frame_id, data } = item else { continue };
            if episode.images.last().is_some_and(|l: &crate::image::LoggedImage| l.stamp.0 == t) {
                repeated += 1;
                continue;
            }
            episode.images.push(crate::image::LoggedImage { stamp: Timestamp(t), frame_id, data });
        }
        if repeated > 0 {
            warnings.push(ReadWarning::DuplicateStamps {
                topic: channels[ii].topic.clone(),
                count: repeated,
                differing: 0,
            });
        }
    }

    // LED points (an image log without them: one frame per image, its points to be detected).
    let (led_topic, led_frame, mut frames) = if let Some(leds) = one(Role::Leds) {
        let led_topic = channels[leds].topic.clone();
        let led_frame = channels[leds].frame_id.clone();
        let mut frames: Vec<(u64, Vec<LedPoint>)> = Vec::with_capacity(channels[leds].events.len());
        let (mut duplicates, mut differing, mut unreadable) = (0, 0, 0);
        for (t, item) in ordered(&mut channels[leds], &mut warnings) {
            let Item::Leds { points, unreadable_ids } = item else { continue };
            unreadable += unreadable_ids;
            match frames.last() {
                Some((last, kept)) if *last == t => {
                    duplicates += 1;
                    differing += usize::from(*kept != points);
                }
                _ => frames.push((t, points)),
            }
        }
        if duplicates > 0 {
            warnings.push(ReadWarning::DuplicateStamps {
                topic: led_topic.clone(),
                count: duplicates,
                differing,
            });
        }
        if unreadable > 0 {
            warnings.push(ReadWarning::UnreadableIds { topic: led_topic.clone(), count: unreadable });
        }
        (led_topic, led_frame, frames)
    } else if let (Some(ii), false) = (one(Role::Image), episode.images.is_empty()) {
        let frame = episode.images.first().map(|i| i.frame_id.clone()).filter(|f| !f.is_empty());
        let frames: Vec<(u64, Vec<LedPoint>)> =
            episode.images.iter().map(|i| (i.stamp.0, Vec::new())).collect();
        (channels[ii].topic.clone(), frame, frames)
    } else {
        if truncated {
            episode.topics = channels.into_iter().map(|c| (c.topic, c.info)).collect();
            episode.warnings = warnings;
            return Ok(episode);
        }
        if let Some(ReadWarning::Ambiguous { candidates, .. }) =
            warnings.iter().find(|w| matches!(w, ReadWarning::Ambiguous { role: Role::Leds, .. }))
        {
            return Err(mapping_error(
                Role::Leds,
                &candidates.join(", "),
                "several topics could be the LED points: map one".into(),
            ));
        }
        return Err(DatasetError::MissingTopic { topic: topics::LEDS });
    };
    let mut non_finite = 0;
    for (_, points) in &mut frames {
        let before = points.len();
        points.retain(|p| p.uv.x.is_finite() && p.uv.y.is_finite());
        non_finite += before - points.len();
    }
    if non_finite > 0 {
        warnings.push(ReadWarning::PointsDropped {
            topic: led_topic.clone(),
            count: non_finite,
            reason: "not finite",
        });
    }

    // Calibration: the first in time order, applied to every frame.
    let mut calibration_frame = None;
    if let Some(ci) = one(Role::Calibration) {
        let calibrations: Vec<(u64, CameraCalibration)> = ordered(&mut channels[ci], &mut warnings)
            .into_iter()
            .filter_map(|(t, item)| match item {
                Item::Calibration(c) => Some((t, *c)),
                _ => None,
            })
            .collect();
        if let Some((t0, first)) = calibrations.first() {
            let changes: Vec<u64> =
                calibrations.windows(2).filter(|w| w[0].1 != w[1].1).map(|w| w[1].0).collect();
            if let Some(&first_ns) = changes.first() {
                warnings.push(ReadWarning::CalibrationChanges { count: changes.len(), first_ns });
            }
            let before = frames.iter().take_while(|(t, _)| t < t0).count();
            if before > 0 {
                warnings.push(ReadWarning::CalibrationLate { frames_before: before });
            }
            let rectified = map.points_rectified
                || episode
                    .metadata
                    .get(crate::POINTS_METADATA)
                    .and_then(|m| m.get("rectified"))
                    .is_some_and(|v| v == "true");
            let model = first.point_model(rectified);
            if let Ok(m) = &model {
                episode.intrinsics = Some(m.intrinsics);
                if let Some(c) = &m.correction {
                    let mut failed = 0;
                    for (_, points) in &mut frames {
                        points.retain_mut(|p| match c.apply(p.uv) {
                            Some(uv) => {
                                p.uv = uv;
                                true
                            }
                            None => {
                                failed += 1;
                                false
                            }
                        });
                    }
                    if failed > 0 {
                        warnings.push(ReadWarning::PointsDropped {
                            topic: led_topic.clone(),
                            count: failed,
                            reason: "outside the distortion model's domain",
                        });
                    }
                }
            }
            calibration_frame = (!first.frame_id.is_empty()).then(|| first.frame_id.clone());
            episode.calibration =
                Some(LoggedCalibration { stamp: Timestamp(*t0), logged: first.clone(), model });
        }
    }

    // Target model.
    if let Some(ti) = one(Role::Target) {
        let targets: Vec<(u64, LedTarget)> = ordered(&mut channels[ti], &mut warnings)
            .into_iter()
            .filter_map(|(t, item)| match item {
                Item::Target(target) => Some((t, target)),
                _ => None,
            })
            .collect();
        let changes = targets.windows(2).filter(|w| w[0].1 != w[1].1).count();
        if changes > 0 {
            warnings.push(ReadWarning::TargetChanges { count: changes });
        }
        if let Some((t, target)) = targets.into_iter().next() {
            episode.target_stamp = Some(Timestamp(t));
            episode.target = Some(target);
        }
    }

    // The transform tree: transform topics and the truth topic.
    let camera = map
        .camera_frame
        .clone()
        .or(led_frame.filter(|f| !f.is_empty()))
        .or(calibration_frame)
        .unwrap_or_else(|| "camera".into())
        .trim_start_matches('/')
        .to_owned();
    let object =
        map.object_frame.clone().unwrap_or_else(|| "object".into()).trim_start_matches('/').to_owned();
    let mut tree = TransformTree::default();
    let mut sources = Vec::new();
    for &i in &selected[&Role::Transforms] {
        let is_static = channels[i].topic.ends_with("tf_static");
        let topic = channels[i].topic.clone();
        for (t, item) in ordered(&mut channels[i], &mut Vec::new()) {
            if let Item::Transforms(list) = item {
                for tr in list {
                    let stamp = if is_static { None } else { Some(tr.stamp.unwrap_or(t)) };
                    tree.insert(&tr.parent, &tr.child, stamp, tr.parent_from_child);
                }
            }
        }
        sources.push(topic);
    }
    let truth_topic = one(Role::Truth).map(|i| channels[i].topic.clone());
    if let Some(i) = one(Role::Truth) {
        for (t, item) in ordered(&mut channels[i], &mut warnings) {
            if let Item::Pose { frame_id, pose } = item {
                let parent = if frame_id.is_empty() {
                    camera.clone()
                } else {
                    frame_id.trim_start_matches('/').to_owned()
                };
                tree.insert(&parent, &object, Some(t), pose);
            }
        }
        sources.insert(0, channels[i].topic.clone());
    }
    tree.finish();
    let truth_path = tree.path(&camera, &object);
    match &truth_path {
        Some(_) => {
            let mut with_truth = 0;
            episode.observations = frames
                .into_iter()
                .map(|(t, points)| {
                    let truth = truth_path.as_ref().and_then(|p| tree.lookup(p, t));
                    with_truth += usize::from(truth.is_some());
                    Observation { stamp: Timestamp(t), points, ground_truth_c_from_o: truth }
                })
                .collect();
            episode.frames.truth_source = Some(format!(
                "{} ({camera} → {object}), {with_truth} of {} frames",
                sources.join(" + "),
                episode.observations.len()
            ));
        }
        None => {
            let asked = truth_topic.is_some() || map.camera_frame.is_some() || map.object_frame.is_some();
            if asked || (tree.has_frame(&object) && tree.has_frame(&camera)) {
                warnings.push(ReadWarning::NoTruth {
                    reason: format!(
                        "no chain of transforms from {camera:?} to {object:?} (frames: {}); set the camera and object frames",
                        tree.frames().join(", ")
                    ),
                });
            }
            episode.observations = frames
                .into_iter()
                .map(|(t, points)| Observation { stamp: Timestamp(t), points, ground_truth_c_from_o: None })
                .collect();
        }
    }

    // Twists, in the camera frame.
    if let Some(wi) = one(Role::Twist) {
        let topic = channels[wi].topic.clone();
        // Per frame: twists converted, how, and twists dropped.
        let mut by_frame: BTreeMap<String, (usize, TwistAction, usize)> = BTreeMap::new();
        let mut twists = Vec::new();
        for (t, item) in ordered(&mut channels[wi], &mut warnings) {
            let Item::Twist { frame_id, twist } = item else { continue };
            let frame = frame_id.trim_start_matches('/');
            if frame.is_empty() || frame == camera {
                twists.push((Timestamp(t), twist));
                continue;
            }
            let path = tree.path(&camera, frame);
            let converted = path.as_ref().and_then(|p| tree.lookup(p, t)).map(|camera_from_frame| {
                let r = camera_from_frame.rotation;
                let angular = r * twist.angular;
                let linear = r * twist.linear;
                if path.as_ref().is_some_and(|p| p.rigid) {
                    let linear = linear + camera_from_frame.translation.vector.cross(&angular);
                    (Twist::new(linear, angular), TwistAction::Transformed)
                } else {
                    (Twist::new(linear, angular), TwistAction::Rotated)
                }
            });
            let entry = by_frame.entry(frame.to_owned()).or_insert((0, TwistAction::Dropped, 0));
            match converted {
                Some((tw, action)) => {
                    entry.0 += 1;
                    entry.1 = action;
                    twists.push((Timestamp(t), tw));
                }
                None => entry.2 += 1,
            }
        }
        for (frame, (converted, action, dropped)) in by_frame {
            if converted > 0 {
                warnings.push(ReadWarning::TwistFrame {
                    topic: topic.clone(),
                    frame: frame.clone(),
                    count: converted,
                    action,
                });
            }
            if dropped > 0 {
                warnings.push(ReadWarning::TwistFrame {
                    topic: topic.clone(),
                    frame,
                    count: dropped,
                    action: TwistAction::Dropped,
                });
            }
        }
        episode.twists = twists;
    }

    // Estimates.
    if let Some(ei) = one(Role::Estimate) {
        episode.estimates = ordered(&mut channels[ei], &mut warnings)
            .into_iter()
            .filter_map(|(t, item)| match item {
                // Its timestamp becomes the frame time the reader used.
                Item::Estimate(e) => {
                    Some(schema::PoseEstimate { timestamp: crate::convert::time(Timestamp(t)), ..*e })
                }
                _ => None,
            })
            .collect();
    }

    // The servoing states pbvs logs, by their topics.
    for c in &mut channels {
        let estimated = match c.topic.as_str() {
            topics::STATE_TRUE => false,
            topics::STATE_ESTIMATED => true,
            _ => continue,
        };
        if c.problem.is_some() {
            continue;
        }
        let states = ordered(c, &mut warnings)
            .into_iter()
            .filter_map(|(t, item)| match item {
                Item::State(x, y) => Some((Timestamp(t), x, y)),
                _ => None,
            })
            .collect();
        c.info.note = Some("the servoing state: kept, not scored".into());
        if estimated {
            episode.estimated_states = states;
        } else {
            episode.true_states = states;
        }
    }

    episode.frames.camera = camera;
    episode.frames.object = object;
    episode.topics = channels.into_iter().map(|c| (c.topic, c.info)).collect();
    episode.warnings = warnings;
    Ok(episode)
}
