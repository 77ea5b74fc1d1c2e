"""MkDocs hook of the documentation site (``hooks:`` in ``mkdocs.yml``).

The code's docstrings name other objects with Sphinx's roles (``:class:`Scenario```,
``:func:`simulate```), which mkdocstrings renders as the role's text before a code span; this
hook drops the role, leaving the name as code.
"""

from __future__ import annotations

import re

#: A Sphinx role before a rendered code span: ``:class:<code>``.
_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|data|mod|attr|exc|obj|const):(<code>)")


def on_page_content(html: str, **_) -> str:
    """The page's HTML with every Sphinx role before a code span removed.

    Args:
        html: the page's content, rendered.

    Returns:
        The same HTML without the roles.
    """
    return _ROLE.sub(r"\1", html)
