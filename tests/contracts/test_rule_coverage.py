"""The project standard, enforced: every named rule of the committed TEAL (a `// <rule>`
comment directly above an `assert`) has a test that proves the contract refuses the attack -
a `test_fail_<rule>` function or a `fails("<rule>")` block in any file below tests/contracts/ -
unless it is listed in EXEMPT with the reason no outside group can reach it."""

from __future__ import annotations

import re
from itertools import pairwise
from pathlib import Path

from mob.contracts.clients.client_base import BUILD_DIR

TESTS = Path(__file__).parent
APPS = ("MobTemplate", "MobJob")

# rule -> why no group sent from outside can make it fail (defence in depth); each one is
# still an `assert`, so a later change that makes it reachable needs a test, not an entry here
EXEMPT: dict[str, str] = {
    "pay_type": "the ABI router asserts the argument's type (pay) before the method body runs "
    "(test_router_checks_txn_argument_type)",
    "collateral_type": "the ABI router asserts the argument's type (pay) before the method body "
    "runs (test_router_checks_txn_argument_type)",
    "mbr_type": "the ABI router asserts the argument's type (pay) before the method body runs "
    "(test_router_checks_txn_argument_type)",
    "report_once": "behind report_by_job: only the Job recorded at award can report, and a Job "
    "reports once (every settlement leaves a non-final status it asserts)",
    "deliver_once": "behind deliver_in_group: prepare_delivery runs only with deliver two "
    "places later, which moves the Job to DELIVERED; a second prepare in the group is refused "
    "by deliver_in_group first (test_fail_deliver_in_group_twice)",
    "listing_free": "behind list_in_group: a listing box exists only while its NFT is in the "
    "Template's custody (prepare_listing runs only with list_nft), so no caller can hold the "
    "total-1 NFT (list_by_owner) while its listing box exists",
    "report_outcome": "behind report_by_job: the Job reports only the constants SETTLED, "
    "REJECTED, LIQUIDATED or LAPSED",
}


def named_rules() -> dict[str, set[str]]:
    """rule -> apps whose committed approval TEAL has `// rule` directly above an `assert`."""
    out: dict[str, set[str]] = {}
    for app in APPS:
        lines = (BUILD_DIR / app / "approval.teal").read_text().splitlines()
        for above, line in pairwise(lines):
            m = re.fullmatch(r"//\s*(\S+)", above.strip())
            if m and line.strip().startswith("assert"):
                out.setdefault(m.group(1), set()).add(app)
    return out


def rules_with_tests() -> set[str]:
    """Rules named by a `test_fail_<rule>` function or a `fails("<rule>")` in every file below tests/contracts."""
    found: set[str] = set()
    for path in TESTS.rglob("*.py"):
        src = path.read_text()
        found.update(re.findall(r"^\s*def (?:test_fail_)(\w+)\s*\(", src, re.MULTILINE))
        found.update(re.findall(r"\bfails\(\s*[\"'](\w+)[\"']\s*\)", src))
    # `<arg>_len`: test_arg_lengths.test_fail_arg_len is parametrized over every application
    # argument of the committed ARC-4 specs (mob.contracts.tools.arg_audit) and asserts that rule name
    from mob.contracts.programs.pyteal_lib import arg_rule_name
    from mob.contracts.tools.arg_audit import audit

    found.update(arg_rule_name(c.arg) for c in audit() if c.app_arg_index is not None)
    return found


def test_rule_parsing_sees_both_programs() -> None:
    rules = named_rules()
    assert {"call_rekey_to_zero", "fee_bound"} <= set(rules)
    assert rules["call_rekey_to_zero"] == set(APPS)
    assert len(rules) > 100


def test_every_rule_has_a_failing_test() -> None:
    rules = named_rules()
    missing = sorted(r for r in rules if r not in rules_with_tests() and r not in EXEMPT)
    assert not missing, (
        "named rules without a test_fail_<rule> or fails('<rule>') in tests/contracts/ "
        f"(add the attack test, or an EXEMPT entry saying why it is unreachable): {missing}"
    )


def test_exemptions_are_current() -> None:
    """An exemption for a rule that no longer exists, or that now has a test, is stale."""
    rules, tested = named_rules(), rules_with_tests()
    assert not sorted(r for r in EXEMPT if r not in rules), "exempt rules not in the TEAL"
    assert not sorted(r for r in EXEMPT if r in tested), "exempt rules that have a test now"


def test_docs_name_existing_tests() -> None:
    """Every test docs/contracts.md names as the proof of a claim exists (no stale names)."""
    doc = (TESTS.parent.parent / "docs" / "contracts.md").read_text()
    named = set(re.findall(r"\b(test_(?:pass|fail|liveness)_\w*[a-z0-9])\b", doc))
    defined: set[str] = set()
    for path in TESTS.rglob("*.py"):
        defined.update(re.findall(r"^\s*def (test_\w+)\s*\(", path.read_text(), re.MULTILINE))
    missing = sorted(n for n in named if n not in defined and not n.endswith("_"))
    assert not missing, f"docs/contracts.md names tests that do not exist: {missing}"
