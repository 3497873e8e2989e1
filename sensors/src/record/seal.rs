//! Seals on bindsim's JSON artefacts (corpus manifests, shard records, checkpoints).
//!
//! A sealed file is pretty JSON whose last member is `"sealed_sha256": "HEX"`, the SHA-256 of
//! the file as it reads without that member. A bit flip or a truncation anywhere in the file
//! breaks the seal or the JSON, so a damaged manifest is refused before anything trusts the
//! hashes and counts it holds. A file without the member (hand-written, or from an earlier
//! bindsim) is read as it is; an edit by hand breaks the seal, and deleting the member accepts
//! the edit.

use super::writer::hex;
use sha2::{Digest, Sha256};
use std::borrow::Cow;

/// The member that holds the seal.
pub const SEAL_MEMBER: &str = "sealed_sha256";

/// The bytes between the sealed object's last member and the seal's hex digits.
const SEAL_OPENING: &str = ",\n  \"sealed_sha256\": \"";
/// The bytes after the hex digits: the end of the top-level object.
const SEAL_CLOSING: &str = "\"\n}\n";

/// `pretty` (one top-level object, as `serde_json::to_string_pretty` writes it, with or
/// without a final newline) with its seal added as the last member.
pub fn seal(pretty: &str) -> String {
    let body = pretty.trim_end_matches('\n');
    let Some(head) = body.strip_suffix("\n}") else {
        // Not a multi-line object (`{}`): nothing a seal could sit in; written as it is.
        return format!("{body}\n");
    };
    let digest = hex(&Sha256::digest(format!("{head}\n}}\n").as_bytes()));
    format!("{head}{SEAL_OPENING}{digest}{SEAL_CLOSING}")
}

/// The text of a possibly sealed file without its seal, once the seal is checked; the error
/// says what is wrong.
pub fn unseal(text: &str) -> Result<Cow<'_, str>, String> {
    let Some(at) = text.rfind(SEAL_OPENING) else {
        if text.contains(&format!("\"{SEAL_MEMBER}\"")) {
            return Err(format!(
                "damaged: its {SEAL_MEMBER} member is not the last line of the object"
            ));
        }
        return Ok(Cow::Borrowed(text));
    };
    let rest = &text[at + SEAL_OPENING.len()..];
    let digits = rest
        .get(..64)
        .filter(|d| d.bytes().all(|b| b.is_ascii_hexdigit()));
    let (Some(digits), true) = (digits, rest.get(64..) == Some(SEAL_CLOSING)) else {
        return Err(format!(
            "damaged or truncated: its {SEAL_MEMBER} member is not 64 hex digits closing the object"
        ));
    };
    let original = format!("{}\n}}\n", &text[..at]);
    let digest = hex(&Sha256::digest(original.as_bytes()));
    if digest != digits {
        return Err(format!(
            "damaged: its SHA-256 {}… does not match its {SEAL_MEMBER} {}… \
             (after an edit by hand, delete the {SEAL_MEMBER} line)",
            &digest[..12],
            &digits[..12]
        ));
    }
    Ok(Cow::Owned(original))
}

#[cfg(test)]
mod tests {
    use super::*;

    const PRETTY: &str =
        "{\n  \"format\": \"x/1\",\n  \"samples\": 12,\n  \"grid\": {\n    \"bins\": 64\n  }\n}";

    #[test]
    fn a_sealed_file_unseals_to_its_text_and_stays_valid_json() {
        let sealed = seal(PRETTY);
        assert!(sealed.ends_with("\"\n}\n"), "{sealed}");
        let value: serde_json::Value = serde_json::from_str(&sealed).expect("json");
        assert_eq!(value[SEAL_MEMBER].as_str().map(str::len), Some(64));
        assert_eq!(unseal(&sealed).expect("intact"), format!("{PRETTY}\n"));
        // Sealing is deterministic: a rerun writes the same bytes.
        assert_eq!(seal(PRETTY), sealed);
        assert_eq!(seal(&format!("{PRETTY}\n")), sealed);
    }

    #[test]
    fn every_bit_flip_and_every_truncation_is_refused() {
        let sealed = seal(PRETTY).into_bytes();
        for i in 0..sealed.len() {
            for bit in 0..8 {
                let mut damaged = sealed.clone();
                damaged[i] ^= 1 << bit;
                let Ok(text) = std::str::from_utf8(&damaged) else {
                    continue; // not text: the reader's UTF-8 check refuses it
                };
                // Either the seal fails, or what is left is not the object that was sealed
                // (its seal member renamed: a parser with unknown members denied refuses it).
                match unseal(text) {
                    Err(_) => {}
                    Ok(unsealed) => {
                        let v: Result<serde_json::Value, _> = serde_json::from_str(&unsealed);
                        let has_foreign_member = v.as_ref().is_ok_and(|v| {
                            v.as_object().is_some_and(|o| {
                                o.keys()
                                    .any(|k| !["format", "samples", "grid"].contains(&&**k))
                            })
                        });
                        assert!(
                            v.is_err() || has_foreign_member,
                            "byte {i} bit {bit} passed: {unsealed}"
                        );
                    }
                }
            }
        }
        for len in 0..sealed.len() {
            let text = std::str::from_utf8(&sealed[..len]).expect("ascii");
            let refused = match unseal(text) {
                Err(_) => true,
                Ok(t) => serde_json::from_str::<serde_json::Value>(&t).is_err(),
            };
            assert!(refused, "truncation to {len} bytes passed");
        }
    }

    #[test]
    fn an_unsealed_file_reads_as_it_is_and_an_edited_one_names_the_fix() {
        assert_eq!(unseal(PRETTY).expect("unsealed"), PRETTY);
        let edited = seal(PRETTY).replace("12", "13");
        let e = unseal(&edited).expect_err("edited");
        assert!(e.contains("delete the sealed_sha256 line"), "{e}");
    }
}
