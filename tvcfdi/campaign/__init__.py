"""Detection-performance campaigns: spec -> runs on Dask (bench twin ->
generated C) -> stored results -> metrics, thresholds, report.

    from tvcfdi.campaign import load_campaign, run_campaign
    summary = run_campaign(load_campaign("campaigns/section63.toml"), "out/section63")

See docs/campaign-format.md.
"""
from tvcfdi.campaign.spec import Campaign, CampaignError, Case, load_campaign
from tvcfdi.campaign.runner import run_campaign
from tvcfdi.campaign.summary import summarize

__all__ = ["Campaign", "CampaignError", "Case", "load_campaign", "run_campaign", "summarize"]
