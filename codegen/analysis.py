"""placeholder"""
def achievable_specs(*a, **k): raise NotImplementedError
fault_signature = decision_table = achievable_specs
