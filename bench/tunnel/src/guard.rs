//! Is an omm controller, plant or bridge live in this domain? The import
//! asks before it publishes anything, and again every second while it runs
//! (docs/monitor.md, "Security"): the import publishes what arrives from
//! the network, so it must never share a domain with a robot.
//!
//! Signs of a live robot, through iceoryx2 (0.9.3):
//! * a live publisher on `omm/<robot>/command` (the controller's),
//!   `omm/<robot>/state` (a plant's or bridge's) or `omm/<robot>/status`
//!   (a controller's telemetry), beyond this process's own;
//! * a live node named `omm-controller…` or `omm-plant…` (the names
//!   `omm-controller`, `omm-plant` and the C API's bridges use).
//!
//! Services are opened (never created) to read their publisher counts;
//! dead nodes' resources are removed first, so a `kill -9`'d robot does
//! not count as live.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use omm_shared::abi::{Command, ControllerStatus, PlantState};
use omm_shared::ipc::{self, IoxConfig, Ipc};

/// Publishers of `service` that belong to this process (not a sign of a robot).
pub type Own<'a> = &'a dyn Fn(&str) -> usize;

fn publishers<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<usize, String> {
    let sn = ServiceName::new(name).map_err(|e| format!("service name '{name}': {e:?}"))?;
    match node.service_builder(&sn).publish_subscribe::<T>().open() {
        Ok(f) => Ok(f.dynamic_config().number_of_publishers()),
        Err(PublishSubscribeOpenError::DoesNotExist) => Ok(0),
        Err(e) => Err(format!(
            "{name} exists but cannot be opened as this omm version's sample type ({e:?}): \
             an omm process of another version?"
        )),
    }
}

/// What shows a live omm controller, plant or bridge in the domain of
/// `cfg` (empty: none). `own` gives this process's publishers per service.
pub fn live_robot_processes(
    node: &Node<Ipc>,
    cfg: &IoxConfig,
    own: Own<'_>,
) -> Result<Vec<String>, String> {
    let _ = ipc::cleanup_dead_nodes(cfg);
    let mut signs = Vec::new();
    Node::<Ipc>::list(cfg, |state| {
        if let NodeState::Alive(view) = state {
            if let Some(d) = view.details() {
                let name = d.name().to_string();
                if name.starts_with("omm-controller") || name.starts_with("omm-plant") {
                    signs.push(format!(
                        "process '{name}' (pid {})",
                        view.id().pid().value()
                    ));
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| format!("listing the iceoryx2 nodes: {e:?}"))?;
    let mut services = Vec::new();
    Ipc::list(cfg, |svc| {
        if let MessagingPattern::PublishSubscribe(_) = svc.static_details.messaging_pattern() {
            let name = svc.static_details.name().to_string();
            let topic = name
                .strip_prefix("omm/")
                .and_then(|r| r.rsplit_once('/'))
                .map(|(_, t)| t.to_string());
            if let Some(t) = topic {
                if matches!(t.as_str(), "command" | "state" | "status") {
                    services.push((name, t));
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| format!("listing the iceoryx2 services: {e:?}"))?;
    for (name, topic) in services {
        let (n, who) = match topic.as_str() {
            "command" => (publishers::<Command>(node, &name), "a controller"),
            "state" => (publishers::<PlantState>(node, &name), "a plant or bridge"),
            _ => (publishers::<ControllerStatus>(node, &name), "a controller"),
        };
        match n {
            Ok(n) => {
                let others = n.saturating_sub(own(&name));
                if others > 0 {
                    signs.push(format!("{name}: {others} live publisher(s) ({who})"));
                }
            }
            Err(e) => signs.push(e),
        }
    }
    Ok(signs)
}
