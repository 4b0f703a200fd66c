"""Assemble README.md from docs/sections/*.md (in a fixed order).

    python scripts/build_readme.py
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORDER = ["00_intro", "model", "identification", "diagnose", "unmodelled", "design",
         "performance", "99_development"]


def main() -> None:
    sec = ROOT / "docs" / "sections"
    parts = []
    for name in ORDER:
        p = sec / f"{name}.md"
        if p.exists():
            parts.append(p.read_text().strip() + "\n")
    extra = sorted(set(q.stem for q in sec.glob("*.md")) - set(ORDER))
    for name in extra:
        parts.append((sec / f"{name}.md").read_text().strip() + "\n")
    (ROOT / "README.md").write_text("\n".join(parts))
    print(f"README.md from {len(parts)} sections")


if __name__ == "__main__":
    main()
