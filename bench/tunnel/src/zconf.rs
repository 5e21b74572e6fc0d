//! The Zenoh configuration of both sides, hardened by default
//! (docs/monitor.md, "Security"):
//!
//! * peer mode with **no** discovery: multicast scouting and gossip off, so
//!   a session connects only to the endpoints given with `--connect`, and a
//!   third party that tells it about other peers makes it connect nowhere;
//! * only `tcp/` (or, with `--tls-*`, only `tls/` with mutual
//!   authentication) links;
//! * every message from the network bounded to [`MAX_MESSAGE`] bytes: the
//!   defragmentation buffer (`transport/link/rx/max_message_size`, 1 GiB by
//!   default) and a low-pass filter on every inbound put, delete, query and
//!   reply;
//! * access control on, default **deny**: inbound only what [`Access`]
//!   names (the export: subscriptions to the telemetry; the import: puts of
//!   the telemetry), from anyone without TLS, and with TLS only from the
//!   certificates whose common name `--tls-peer-cn` names.

use std::path::PathBuf;

/// Largest message accepted from the network [bytes]: above every omm
/// sample (the largest, `omm::Trajectory.v1`, is 9,760 B; a status 320 B)
/// plus its key and attachment, far below Zenoh's default of 1 GiB.
pub const MAX_MESSAGE: usize = 16 * 1024;

/// Mutual TLS: this side's certificate and key (for listening and for
/// connecting) and the certificate authority the other side's must chain to.
#[derive(Debug, Clone)]
pub struct Tls {
    /// This side's certificate (PEM).
    pub cert: PathBuf,
    /// Its private key (PEM).
    pub key: PathBuf,
    /// The certificate authority (PEM) that signed both sides' certificates.
    pub ca: PathBuf,
    /// Common names of the certificates the other side may present to be
    /// granted [`Access`] (every other certificate of the CA gets nothing).
    pub peer_cn: Vec<String>,
}

/// What the network may do to this side (Zenoh ACL, ingress).
#[derive(Debug, Clone, Default)]
pub struct Access {
    /// Key expressions the other side may put on.
    pub put: Vec<String>,
    /// Key expressions the other side may declare subscribers on (so that
    /// this side's puts reach it).
    pub subscribe: Vec<String>,
}

/// The messages Zenoh's access control knows.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
];

/// The access-control section (`access_control`) for `access`.
pub fn acl(access: &Access, tls: Option<&Tls>) -> serde_json::Value {
    use serde_json::json;
    let mut rules = vec![json!({
        "id": "out", "messages": ALL_MESSAGES, "flows": ["egress"],
        "permission": "allow", "key_exprs": ["**"],
    })];
    let mut ids = vec!["out"];
    if !access.put.is_empty() {
        rules.push(json!({
            "id": "in-put", "messages": ["put"], "flows": ["ingress"],
            "permission": "allow", "key_exprs": access.put,
        }));
        ids.push("in-put");
    }
    if !access.subscribe.is_empty() {
        rules.push(json!({
            "id": "in-sub", "messages": ["declare_subscriber"], "flows": ["ingress"],
            "permission": "allow", "key_exprs": access.subscribe,
        }));
        ids.push("in-sub");
    }
    // Without TLS, the only subject is anyone (an empty subject is a
    // wildcard); with TLS, only the named certificates: a session with
    // another certificate of the same CA matches no subject and gets the
    // default, deny, for everything.
    let subject = match tls {
        None => json!({ "id": "peer" }),
        Some(t) => json!({ "id": "peer", "cert_common_names": t.peer_cn }),
    };
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [subject],
        "policies": [{ "rules": ids, "subjects": ["peer"] }],
    })
}

/// The Zenoh configuration: endpoints, the hardening above, TLS if given.
pub fn config(
    listen: &[String],
    connect: &[String],
    tls: Option<&Tls>,
    access: &Access,
) -> Result<zenoh::Config, String> {
    use serde_json::json;
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: serde_json::Value| {
        c.insert_json5(k, &v.to_string())
            .map_err(|e| format!("zenoh configuration {k} = {v}: {e}"))
    };
    set("mode", json!("peer"))?;
    set("scouting/multicast/enabled", json!(false))?;
    set("scouting/gossip/enabled", json!(false))?;
    set("listen/endpoints", json!(listen))?;
    set("connect/endpoints", json!(connect))?;
    set("adminspace/enabled", json!(false))?;
    set("transport/link/rx/max_message_size", json!(MAX_MESSAGE))?;
    set(
        "low_pass_filter",
        json!([{
            "id": "max-size", "flows": ["ingress"],
            "messages": ["put", "delete", "query", "reply"],
            "key_exprs": ["**"], "size_limit": MAX_MESSAGE,
        }]),
    )?;
    set("access_control", acl(access, tls))?;
    match tls {
        None => set("transport/link/protocols", json!(["tcp"]))?,
        Some(t) => {
            let path = |p: &PathBuf| json!(p.display().to_string());
            set("transport/link/protocols", json!(["tls"]))?;
            set("transport/link/tls/root_ca_certificate", path(&t.ca))?;
            set("transport/link/tls/listen_certificate", path(&t.cert))?;
            set("transport/link/tls/listen_private_key", path(&t.key))?;
            set("transport/link/tls/connect_certificate", path(&t.cert))?;
            set("transport/link/tls/connect_private_key", path(&t.key))?;
            set("transport/link/tls/enable_mtls", json!(true))?;
            set("transport/link/tls/verify_name_on_connect", json!(true))?;
            set("transport/link/tls/close_link_on_expiration", json!(true))?;
        }
    }
    Ok(c)
}

/// Checks an endpoint given as `flag`: `tcp/HOST:PORT` without TLS,
/// `tls/HOST:PORT` with it. Returns a warning for plain TCP on an address
/// that is not loopback.
pub fn check_endpoint(flag: &str, ep: &str, tls: bool) -> Result<Option<String>, String> {
    let (proto, addr) = ep.split_once('/').unwrap_or(("", ep));
    let addr = addr.split(['?', '#']).next().unwrap_or("");
    match (proto, tls) {
        ("tcp", false) | ("tls", true) => {}
        ("tcp", true) => {
            return Err(format!(
                "command line {flag} {ep}: plain TCP while --tls-cert/--tls-key/--tls-ca are \
                 given; use tls/{addr}"
            ))
        }
        ("tls", false) => {
            return Err(format!(
                "command line {flag} {ep}: a TLS endpoint needs --tls-cert, --tls-key, --tls-ca \
                 and --tls-peer-cn (docs/monitor.md, \"Mutual TLS\")"
            ))
        }
        _ => {
            return Err(format!(
                "command line {flag} {ep}: must be tcp/HOST:PORT (e.g. tcp/127.0.0.1:7447) or, \
                 with mutual TLS, tls/HOST:PORT"
            ))
        }
    }
    let Some((host, port)) = addr.rsplit_once(':') else {
        return Err(format!(
            "command line {flag} {ep}: must name HOST:PORT (e.g. {proto}/127.0.0.1:7447)"
        ));
    };
    if port.parse::<u16>().is_err() {
        return Err(format!(
            "command line {flag} {ep}: port '{port}' must be 0..=65535"
        ));
    }
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let loopback = host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback());
    Ok((proto == "tcp" && !loopback).then(|| {
        format!(
            "warning: {flag} {ep} is plain TCP on an address that is not loopback: anyone who \
             reaches it can read this telemetry and, unauthenticated, talk to this tunnel; use \
             mutual TLS between hosts (tls/..., --tls-cert, --tls-key, --tls-ca, --tls-peer-cn; \
             docs/monitor.md)"
        )
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked_and_plain_tcp_off_loopback_warns() {
        assert_eq!(
            check_endpoint("--listen", "tcp/127.0.0.1:7447", false),
            Ok(None)
        );
        assert_eq!(
            check_endpoint("--listen", "tcp/[::1]:7447", false),
            Ok(None)
        );
        assert_eq!(
            check_endpoint("--listen", "tcp/localhost:7447", false),
            Ok(None)
        );
        assert!(check_endpoint("--listen", "tcp/0.0.0.0:7447", false)
            .unwrap()
            .unwrap()
            .contains("not loopback"));
        assert!(check_endpoint("--connect", "tcp/192.168.1.10:7447", false)
            .unwrap()
            .is_some());
        assert_eq!(
            check_endpoint("--listen", "tls/0.0.0.0:7447", true),
            Ok(None)
        );
        assert!(check_endpoint("--listen", "tcp/127.0.0.1:7447", true)
            .unwrap_err()
            .contains("plain TCP"));
        assert!(check_endpoint("--listen", "tls/127.0.0.1:7447", false)
            .unwrap_err()
            .contains("--tls-cert"));
        assert!(check_endpoint("--listen", "udp/127.0.0.1:7447", false).is_err());
        assert!(check_endpoint("--listen", "tcp/127.0.0.1", false).is_err());
        assert!(check_endpoint("--listen", "tcp/127.0.0.1:99999", false).is_err());
    }

    #[test]
    fn the_configuration_is_accepted_by_zenoh_and_denies_by_default() {
        let access = Access {
            put: vec!["omm/*/status".into()],
            subscribe: vec![],
        };
        let tls = Tls {
            cert: "c.pem".into(),
            key: "k.pem".into(),
            ca: "ca.pem".into(),
            peer_cn: vec!["robot-export".into()],
        };
        for t in [None, Some(&tls)] {
            let c = config(&["tcp/127.0.0.1:0".into()], &[], t, &access).unwrap();
            let j: serde_json::Value =
                serde_json::from_str(&c.get_json("access_control").unwrap()).unwrap();
            assert_eq!(j["default_permission"], "deny", "{j}");
            assert_eq!(j["enabled"], true, "{j}");
            let gossip = c.get_json("scouting/gossip/enabled").unwrap();
            assert_eq!(gossip, "false");
            let max = c.get_json("transport/link/rx/max_message_size").unwrap();
            assert_eq!(max, MAX_MESSAGE.to_string());
        }
        let a = acl(&access, Some(&tls));
        assert_eq!(a["subjects"][0]["cert_common_names"][0], "robot-export");
    }
}
