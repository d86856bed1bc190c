"""One router per resource: jobs, results (generations, pareto, history, individuals), export, system."""
